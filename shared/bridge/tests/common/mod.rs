//! A veth pair for the bridge's tests over a real interface (root, iproute2).

/// Run `ip ARGS`, failing the test with its stderr.
pub fn ip(args: &[&str]) {
    let o = std::process::Command::new("ip")
        .args(args)
        .output()
        .expect("ip (iproute2)");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "ip {args:?}: {err}");
}

/// The pair `<prefix><pid>h` (the bridge's end) and `<prefix><pid>d` (the
/// drive's), both down. Dropping it deletes the pair, also when the test
/// fails, and the bridge's lock file for the interface.
pub struct Veth {
    pub host: String,
    pub far: String,
}

impl Veth {
    pub fn new(prefix: &str) -> Self {
        // SAFETY: geteuid has no preconditions.
        let root = unsafe { libc::geteuid() } == 0;
        assert!(
            root,
            "a veth pair and raw sockets need root (CI runs as root)"
        );
        let id = std::process::id() % 100_000;
        let v = Self {
            host: format!("{prefix}{id}h"),
            far: format!("{prefix}{id}d"),
        };
        ip(&[
            "link", "add", &v.host, "type", "veth", "peer", "name", &v.far,
        ]);
        v
    }
}

impl Drop for Veth {
    fn drop(&mut self) {
        let _ = std::process::Command::new("ip")
            .args(["link", "del", &self.host])
            .output();
        let lock = format!("/run/lock/slosh-ethercat-{}.lock", self.host);
        let _ = std::fs::remove_file(lock);
    }
}
