//! Raw Ethernet frames of one EtherType on one interface: an `AF_PACKET`
//! socket bound to the interface, sending and receiving whole frames
//! (header included) into the caller's buffers, so a cycle's exchange
//! allocates nothing. Both the EtherCAT bridge and the simulated drive use
//! it; opening needs root or `CAP_NET_RAW`.

use std::io;
use std::os::fd::OwnedFd;
use std::time::Duration;

use rustix::net::addr::{SocketAddrArg, SocketAddrLen, SocketAddrOpaque};
use rustix::net::sockopt::{self, Timeout};
use rustix::net::{AddressFamily, Protocol, RecvFlags, SendFlags, SocketType};

/// EtherCAT's EtherType (IEC 61158-4-12).
pub const ETHERTYPE_ETHERCAT: u16 = 0x88A4;

/// A socket on one interface.
#[derive(Debug)]
pub struct PacketSocket {
    fd: OwnedFd,
}

/// `struct sockaddr_ll` for `bind`: the interface and the EtherType.
struct LinkAddr(libc::sockaddr_ll);

// SAFETY: the pointer is to a live, fully initialised sockaddr_ll and the
// length is its size, valid for the duration of the call.
unsafe impl SocketAddrArg for LinkAddr {
    unsafe fn with_sockaddr<R>(
        &self,
        f: impl FnOnce(*const SocketAddrOpaque, SocketAddrLen) -> R,
    ) -> R {
        f(
            (&self.0 as *const libc::sockaddr_ll).cast(),
            size_of::<libc::sockaddr_ll>() as SocketAddrLen,
        )
    }
}

impl PacketSocket {
    /// Open `interface` for frames of `ethertype`; a receive waits at most
    /// `read_timeout`. The error names the interface and what to do.
    pub fn open(interface: &str, ethertype: u16, read_timeout: Duration) -> Result<Self, String> {
        let proto = Protocol::from_raw(
            std::num::NonZeroU32::new(u32::from(ethertype.to_be()))
                .ok_or_else(|| "EtherType 0 is not a protocol".to_string())?,
        );
        let fd = rustix::net::socket(AddressFamily::PACKET, SocketType::RAW, Some(proto)).map_err(
            |e| match e {
                rustix::io::Errno::PERM | rustix::io::Errno::ACCESS => {
                    format!("interface {interface}: raw socket: {e} (needs root or CAP_NET_RAW)")
                }
                e => format!("interface {interface}: raw socket: {e}"),
            },
        )?;
        let index = rustix::net::netdevice::name_to_index(&fd, interface)
            .map_err(|_| format!("interface {interface}: no such interface"))?;
        if !is_up(interface)? {
            return Err(format!(
                "interface {interface}: is down (ip link set {interface} up)"
            ));
        }
        // SAFETY: sockaddr_ll is plain data; all-zero is a valid value.
        let mut addr: libc::sockaddr_ll = unsafe { std::mem::zeroed() };
        addr.sll_family = libc::AF_PACKET as u16;
        addr.sll_protocol = ethertype.to_be();
        addr.sll_ifindex = index as i32;
        rustix::net::bind(&fd, &LinkAddr(addr))
            .map_err(|e| format!("interface {interface}: bind: {e}"))?;
        sockopt::set_socket_timeout(&fd, Timeout::Recv, Some(read_timeout))
            .map_err(|e| format!("interface {interface}: receive timeout: {e}"))?;
        Ok(Self { fd })
    }

    /// Send one whole frame (Ethernet header included).
    pub fn send(&self, frame: &[u8]) -> io::Result<usize> {
        Ok(rustix::net::send(&self.fd, frame, SendFlags::empty())?)
    }

    /// Receive one frame into `buf`: its length (cut to `buf`), or None
    /// when the read timeout passed or a signal interrupted the wait.
    pub fn recv(&self, buf: &mut [u8]) -> io::Result<Option<usize>> {
        match rustix::net::recv(&self.fd, &mut *buf, RecvFlags::empty()) {
            Ok((n, _)) => Ok(Some(n)),
            Err(rustix::io::Errno::AGAIN | rustix::io::Errno::INTR) => Ok(None),
            Err(e) => Err(e.into()),
        }
    }
}

/// One user of an interface at a time, machine-wide: a second main device
/// on the same segment would fight the first for the drive (`slosh drive`
/// taking it to INIT under a running move). An flock(2) on a file in
/// /run/lock, released by the kernel when the holder dies.
#[derive(Debug)]
pub struct InterfaceLock {
    _file: std::fs::File,
}

impl InterfaceLock {
    /// The directory of the lock files.
    pub const DIR: &'static str = "/run/lock";

    /// Take the lock of `interface` or say who has it.
    pub fn take(interface: &str) -> Result<Self, String> {
        use std::os::unix::fs::OpenOptionsExt;
        // No lock file for a name that is no interface (a typo).
        if !std::path::Path::new("/sys/class/net")
            .join(interface)
            .exists()
        {
            return Err(format!("interface {interface}: no such interface"));
        }
        let path = format!("{}/slosh-ethercat-{interface}.lock", Self::DIR);
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
            .open(&path)
            .map_err(|e| format!("interface {interface}: lock {path}: {e}"))?;
        match rustix::fs::flock(&file, rustix::fs::FlockOperation::NonBlockingLockExclusive) {
            Ok(()) => Ok(Self { _file: file }),
            Err(rustix::io::Errno::WOULDBLOCK) => Err(format!(
                "interface {interface}: in use by another slosh (a run or `slosh drive`; it holds {path})"
            )),
            Err(e) => Err(format!("interface {interface}: lock {path}: {e}")),
        }
    }
}

/// IFF_UP from sysfs (read once, at open).
fn is_up(interface: &str) -> Result<bool, String> {
    let path = format!("/sys/class/net/{interface}/flags");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| format!("interface {interface}: {path}: {e}"))?;
    let flags = u32::from_str_radix(text.trim().trim_start_matches("0x"), 16)
        .map_err(|e| format!("interface {interface}: {path}: {e}"))?;
    Ok(flags & libc::IFF_UP as u32 != 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn need_root() {
        // SAFETY: geteuid has no preconditions.
        let uid = unsafe { libc::geteuid() };
        assert_eq!(uid, 0, "raw sockets need root (CI runs as root)");
    }

    #[test]
    fn an_interface_has_one_user_at_a_time() {
        let name = "lo";
        let e = InterfaceLock::take("nosuchif0").unwrap_err();
        assert!(e.contains("no such interface"), "{e}");
        assert!(!std::path::Path::new("/run/lock/slosh-ethercat-nosuchif0.lock").exists());
        let first = InterfaceLock::take(name).unwrap();
        let e = InterfaceLock::take(name).unwrap_err();
        assert!(e.contains("in use by another slosh"), "{e}");
        drop(first);
        drop(InterfaceLock::take(name).unwrap());
        let _ = std::fs::remove_file(format!("{}/slosh-ethercat-{name}.lock", InterfaceLock::DIR));
    }

    #[test]
    fn a_frame_sent_on_loopback_comes_back_whole_and_a_quiet_wait_times_out() {
        need_root();
        let t = Duration::from_millis(20);
        let a = PacketSocket::open("lo", ETHERTYPE_ETHERCAT, t).unwrap();
        let b = PacketSocket::open("lo", ETHERTYPE_ETHERCAT, t).unwrap();
        let mut frame = [0u8; 60];
        frame[..6].fill(0xff);
        frame[6..12].copy_from_slice(&[0x02, 0, 0, 0, 0, 7]);
        frame[12..14].copy_from_slice(&ETHERTYPE_ETHERCAT.to_be_bytes());
        for (i, x) in frame[14..].iter_mut().enumerate() {
            *x = i as u8;
        }
        assert_eq!(a.send(&frame).unwrap(), frame.len());
        let mut buf = [0u8; 1514];
        let n = b.recv(&mut buf).unwrap().expect("the frame arrives");
        assert_eq!(&buf[..n], &frame[..]);
        // Other EtherTypes are not delivered: an IPv4-typed frame never is.
        let mut other = frame;
        other[12..14].copy_from_slice(&0x0800u16.to_be_bytes());
        a.send(&other).unwrap();
        let mut rest = Vec::new();
        while let Some(n) = b.recv(&mut buf).unwrap() {
            rest.push(buf[..n].to_vec());
        }
        assert!(
            rest.iter()
                .all(|f| f[12..14] == ETHERTYPE_ETHERCAT.to_be_bytes()),
            "a frame of another EtherType was delivered"
        );
    }

    #[test]
    fn a_missing_interface_is_named() {
        // Without CAP_NET_RAW the socket itself is refused, which names the
        // interface too.
        let e = PacketSocket::open("nosuchif0", ETHERTYPE_ETHERCAT, Duration::from_millis(1))
            .unwrap_err();
        assert!(e.starts_with("interface nosuchif0: "), "{e}");
    }
}
