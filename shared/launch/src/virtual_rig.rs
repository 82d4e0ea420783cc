//! A virtual rig (`[virtual_rig]` of a launch profile): a network
//! namespace with one end of a veth pair, the simulated drive
//! (slosh-drive-sim) answering on it, and the EtherCAT bridge on the other
//! end. Up before the stack starts, and down again (drive stopped, link
//! and namespace deleted) when the guard is dropped: after the run, a
//! failure or Ctrl-C.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde::Deserialize;
use slosh_bridge::ethercat::EthercatConfig;

use crate::LaunchError;

/// `[virtual_rig]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VirtualRigSection {
    /// Network namespace the drive lives in (made and removed here).
    pub namespace: String,
    /// The drive's end of the veth pair (inside the namespace); the other
    /// end is `bridge.ethercat.interface`.
    pub drive_interface: String,
    /// CPU of the simulated drive.
    pub drive_cpu: Option<usize>,
    /// Its SCHED_FIFO priority (0: normal), below the chain's: a real drive
    /// answers in hardware, the simulated one must not wait behind it.
    #[serde(default)]
    pub drive_fifo: i32,
}

impl VirtualRigSection {
    /// Field checks; the error is `(field, reason)`.
    pub fn check(&self) -> Result<(), (String, String)> {
        let name_ok = |s: &str| {
            !s.is_empty()
                && s.len() <= 15
                && s.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        };
        if !name_ok(&self.namespace) {
            return Err((
                "virtual_rig.namespace".into(),
                format!(
                    "must be 1-15 letters, digits, '-' or '_', got {:?}",
                    self.namespace
                ),
            ));
        }
        if !name_ok(&self.drive_interface) {
            return Err((
                "virtual_rig.drive_interface".into(),
                format!(
                    "must be 1-15 letters, digits, '-' or '_', got {:?}",
                    self.drive_interface
                ),
            ));
        }
        if !(0..=99).contains(&self.drive_fifo) {
            return Err((
                "virtual_rig.drive_fifo".into(),
                format!("must be 0 (off) or 1..=99, got {}", self.drive_fifo),
            ));
        }
        Ok(())
    }
}

/// The rig while it is up.
pub struct VirtualRig {
    namespace: String,
    host: String,
    drive: Option<Child>,
    /// Where the drive writes its log.
    pub log: PathBuf,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let o = Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("ip {}: {e} (iproute2 is needed)", args.join(" ")))?;
    if o.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&o.stderr).trim()
        ))
    }
}

impl VirtualRig {
    /// Make the namespace and the link, start the drive on `scenario`'s
    /// container; `inject` goes to the drive (drive-fault@T, link-loss@T+D).
    pub fn up(
        rig: &VirtualRigSection,
        ec: &EthercatConfig,
        scenario: &Path,
        bins: &Path,
        out: &Path,
        inject: &[String],
    ) -> Result<Self, LaunchError> {
        let fail = |e: String| LaunchError::Failed(format!("virtual rig: {e}"));
        if Path::new("/sys/class/net").join(&ec.interface).exists() {
            return Err(LaunchError::Input(format!(
                "virtual rig: interface {} exists already (another virtual rig? `ip link del {}`)",
                ec.interface, ec.interface
            )));
        }
        let drive_bin = bins.join("slosh-drive-sim");
        if !drive_bin.is_file() {
            return Err(LaunchError::Input(format!(
                "{}: missing; build the workspace first (cargo build --workspace --release)",
                drive_bin.display()
            )));
        }
        ip(&["netns", "add", &rig.namespace]).map_err(fail)?;
        // From here on the guard removes what was made.
        let mut me = Self {
            namespace: rig.namespace.clone(),
            host: ec.interface.clone(),
            drive: None,
            log: out.join("drive.json"),
        };
        let (h, d, ns) = (&ec.interface, &rig.drive_interface, &rig.namespace);
        ip(&["link", "add", h, "type", "veth", "peer", "name", d]).map_err(fail)?;
        ip(&["link", "set", d, "netns", ns]).map_err(fail)?;
        ip(&["link", "set", h, "up"]).map_err(fail)?;
        ip(&["-n", ns, "link", "set", d, "up"]).map_err(fail)?;
        let _ = std::fs::remove_file(&me.log);
        let mut cmd = Command::new("ip");
        cmd.args(["netns", "exec", ns]);
        if let Some(c) = rig.drive_cpu {
            cmd.args(["taskset", "-c", &c.to_string()]);
        }
        if rig.drive_fifo > 0 {
            cmd.args(["chrt", "-f", &rig.drive_fifo.to_string()]);
        }
        cmd.arg(&drive_bin)
            .arg("--interface")
            .arg(d)
            .arg("--scenario")
            .arg(scenario)
            .arg("--pulses-per-rev")
            .arg(ec.pulses_per_rev.to_string())
            .arg("--travel-per-rev")
            .arg(ec.travel_per_rev.to_string())
            .arg("--direction")
            .arg(ec.direction.to_string())
            .arg("--log")
            .arg(&me.log);
        for i in inject {
            cmd.arg("--inject").arg(i);
        }
        let child = cmd
            .stdin(Stdio::null())
            .spawn()
            .map_err(|e| fail(format!("start {}: {e}", drive_bin.display())))?;
        me.drive = Some(child);
        // The drive opens its socket quickly; give it that long.
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_millis(300) {
            if let Some(c) = me.drive.as_mut() {
                if let Ok(Some(st)) = c.try_wait() {
                    me.drive = None;
                    return Err(fail(format!("slosh-drive-sim exited at start ({st})")));
                }
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        Ok(me)
    }
}

impl Drop for VirtualRig {
    fn drop(&mut self) {
        if let Some(mut c) = self.drive.take() {
            // `ip netns exec` passes the signal on; the drive writes its log.
            // SAFETY: plain kill(2) on our child's pid.
            unsafe {
                libc::kill(c.id() as i32, libc::SIGTERM);
            }
            let t0 = Instant::now();
            loop {
                match c.try_wait() {
                    Ok(Some(_)) => break,
                    _ if t0.elapsed() > Duration::from_secs(3) => {
                        let _ = c.kill();
                        let _ = c.wait();
                        break;
                    }
                    _ => std::thread::sleep(Duration::from_millis(20)),
                }
            }
        }
        // Deleting one end deletes the pair (also the end in the namespace).
        let _ = ip(&["link", "del", &self.host]);
        if let Err(e) = ip(&["netns", "del", &self.namespace]) {
            tracing::warn!("virtual rig: {e}");
        }
    }
}
