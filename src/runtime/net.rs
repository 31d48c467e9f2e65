//! The ingress socket layer, without decoding: UDP and raw Ethernet, batched receive, source filter.
//!
//! - UDP ([`IngressSocket::udp`]): a socket2 socket with the configured receive buffer (forced
//!   beyond `net.core.rmem_max` with SO_RCVBUFFORCE when the process may), bind address and optional
//!   SO_BINDTODEVICE, non-blocking.
//! - Raw Ethernet ([`IngressSocket::ethernet`]): a [`PacketSocket`], AF_PACKET/SOCK_RAW for one
//!   EtherType (0x88B5, the IEEE "local experimental" type the skin boxes use) bound to a named
//!   interface. Needs CAP_NET_RAW. Frames the host itself sends (PACKET_OUTGOING) are ignored; the
//!   handed-over bytes are the payload after the 14-byte Ethernet header; the source is the
//!   frame's source MAC. [`PacketSocket`] is also the skin simulator's boxes' socket.
//!
//! Both receive in batches with `recvmmsg(2)` into buffers preallocated by [`IngressSocket`]'s
//! constructor: one system call for up to `batch` datagrams, no allocation per datagram. Every
//! datagram is checked against a [`SourceFilter`] (the box's configured IP or MAC); rejects are
//! counted, accepted ones are handed to the caller's closure as `(&[u8], Source)`.
//!
//! Datagrams the kernel dropped before they were read (the receive buffer was full) are counted
//! too: both kinds enable SO_RXQ_OVFL, so every datagram carries the socket's cumulative drop
//! count as a control message; [`BatchResult::kernel_drops`] is what grew since the previous one.
//! (The count comes with the next datagram read: a drop after the last one shows with the next.)
//!
//! [`AsyncIngress`] registers the socket with tokio (`AsyncFd`) so an ingress task can
//! `recv(...).await` a batch.

use std::ffi::CString;
use std::io;
use std::mem::{size_of, zeroed};
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, SocketAddrV4, SocketAddrV6};
use std::os::fd::{AsRawFd, RawFd};

use socket2::{Domain, Protocol, Socket, Type};

use crate::skin::{InterfaceBox, Transport};

/// The skin boxes' EtherType (IEEE 802 local experimental 1), as the protocol defines it.
pub const SKIN_ETHERTYPE: u16 = skin_protocol::ETHERTYPE;
/// Length of an Ethernet II header (dst, src, type), as the protocol defines it (SPEC.md 2.2).
pub const ETH_HEADER_LEN: usize = skin_protocol::ethernet::HEADER_LEN;

const SO_RCVBUFFORCE: libc::c_int = 33;
const PACKET_OUTGOING: u8 = 4;

/// A MAC address.
pub type MacAddr = [u8; 6];

/// Parses `aa:bb:cc:dd:ee:ff` (or with `-`).
pub fn parse_mac(s: &str) -> Result<MacAddr, NetError> {
    let mut mac = [0u8; 6];
    let mut parts = s.trim().split([':', '-']);
    for b in &mut mac {
        let p = parts.next().ok_or_else(|| NetError::BadMac(s.into()))?;
        if p.len() != 2 {
            return Err(NetError::BadMac(s.into()));
        }
        *b = u8::from_str_radix(p, 16).map_err(|_| NetError::BadMac(s.into()))?;
    }
    if parts.next().is_some() {
        return Err(NetError::BadMac(s.into()));
    }
    Ok(mac)
}

/// Where a datagram came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Source {
    Udp(SocketAddr),
    Ethernet(MacAddr),
}

/// Which sources are accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceFilter {
    /// Everything (tests, captures).
    Any,
    /// UDP datagrams from this IP (any port).
    Ip(IpAddr),
    /// Ethernet frames with this source MAC.
    Mac(MacAddr),
}

impl SourceFilter {
    pub fn accepts(&self, s: &Source) -> bool {
        match (self, s) {
            (SourceFilter::Any, _) => true,
            (SourceFilter::Ip(ip), Source::Udp(a)) => a.ip() == *ip || v4_mapped(a.ip()) == Some(*ip),
            (SourceFilter::Mac(m), Source::Ethernet(x)) => m == x,
            _ => false,
        }
    }
}

fn v4_mapped(ip: IpAddr) -> Option<IpAddr> {
    match ip {
        IpAddr::V6(v6) => v6.to_ipv4_mapped().map(IpAddr::V4),
        IpAddr::V4(_) => None,
    }
}

/// Configuration errors.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NetError {
    BadMac(String),
    BadAddress(String),
    Missing(&'static str),
}

impl std::fmt::Display for NetError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NetError::BadMac(s) => write!(f, "not a MAC address (aa:bb:cc:dd:ee:ff): {s:?}"),
            NetError::BadAddress(s) => write!(f, "not an address: {s:?}"),
            NetError::Missing(what) => write!(f, "missing {what}"),
        }
    }
}

impl std::error::Error for NetError {}

/// How one ingress socket is opened.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SocketConfig {
    Udp {
        bind: SocketAddr,
        /// SO_BINDTODEVICE.
        interface: Option<String>,
        recv_buffer: usize,
        source: SourceFilter,
    },
    Ethernet {
        interface: String,
        ethertype: u16,
        recv_buffer: usize,
        source: SourceFilter,
    },
}

impl SocketConfig {
    /// From a `[[skin.box]]` entry: `listen` + `source` IP (+ `interface`) for UDP, `interface` +
    /// `source` MAC for Ethernet.
    pub fn from_box(b: &InterfaceBox) -> Result<Self, NetError> {
        match b.transport {
            Transport::Udp => {
                let listen = b.listen.as_deref().ok_or(NetError::Missing("skin.box.listen"))?;
                let bind: SocketAddr = listen.parse().map_err(|_| NetError::BadAddress(listen.into()))?;
                let ip: IpAddr = b.source.parse().map_err(|_| NetError::BadAddress(b.source.clone()))?;
                Ok(SocketConfig::Udp {
                    bind,
                    interface: b.interface.clone(),
                    recv_buffer: b.recv_buffer,
                    source: SourceFilter::Ip(ip),
                })
            }
            Transport::Ethernet => Ok(SocketConfig::Ethernet {
                interface: b.interface.clone().ok_or(NetError::Missing("skin.box.interface"))?,
                ethertype: SKIN_ETHERTYPE,
                recv_buffer: b.recv_buffer,
                source: SourceFilter::Mac(parse_mac(&b.source)?),
            }),
        }
    }
}

/// What one batch did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BatchResult {
    /// Datagrams taken from the socket.
    pub received: usize,
    /// Handed to the closure.
    pub accepted: usize,
    /// From a source the filter rejected (foreign sources).
    pub rejected: usize,
    /// Truncated (larger than the buffer) or shorter than an Ethernet header: dropped.
    pub malformed: usize,
    /// Bytes handed to the closure.
    pub bytes: usize,
    /// Datagrams the kernel dropped (receive buffer full) since the previous batch, from any
    /// source: counted from SO_RXQ_OVFL, whose count the datagrams read carry.
    pub kernel_drops: u64,
}

/// Preallocated recvmmsg state: `batch` buffers of `max_len` bytes and their headers.
struct RecvBatch {
    data: Box<[u8]>,
    max_len: usize,
    addrs: Box<[libc::sockaddr_storage]>,
    iovecs: Box<[libc::iovec]>,
    msgs: Box<[libc::mmsghdr]>,
    /// Control-message space per datagram (u64 words: cmsghdr alignment).
    control: Box<[u64]>,
}

/// Control-message space per datagram [u64 words]: one SO_RXQ_OVFL (a u32) with room to spare.
const CONTROL_WORDS: usize = 8;

// SAFETY: the raw pointers in `iovecs`/`msgs` point only into this struct's own heap buffers
// (`data`, `addrs`, `iovecs`), which move with it; nothing is shared.
unsafe impl Send for RecvBatch {}
// SAFETY: the pointers are only dereferenced (by recvmmsg) through `&mut self`; a shared
// reference reads plain fields only, so sharing one across threads (a tokio task holding the
// socket across an await) cannot race.
unsafe impl Sync for RecvBatch {}

impl RecvBatch {
    fn new(batch: usize, max_len: usize) -> Self {
        let batch = batch.max(1);
        let max_len = max_len.max(64);
        // SAFETY: plain C structs, all-zero is a valid value.
        let (addrs, iovecs, msgs) = unsafe {
            (
                (0..batch).map(|_| zeroed::<libc::sockaddr_storage>()).collect::<Box<[_]>>(),
                (0..batch).map(|_| zeroed::<libc::iovec>()).collect::<Box<[_]>>(),
                (0..batch).map(|_| zeroed::<libc::mmsghdr>()).collect::<Box<[_]>>(),
            )
        };
        Self {
            data: vec![0u8; batch * max_len].into_boxed_slice(),
            max_len,
            addrs,
            iovecs,
            msgs,
            control: vec![0u64; batch * CONTROL_WORDS].into_boxed_slice(),
        }
    }

    fn batch(&self) -> usize {
        self.msgs.len()
    }

    /// One non-blocking recvmmsg; `Ok(0)` when nothing is waiting.
    fn recv(&mut self, fd: RawFd) -> io::Result<usize> {
        let n = self.batch();
        let base = self.data.as_mut_ptr();
        let control = self.control.as_mut_ptr();
        for i in 0..n {
            // SAFETY: i * max_len + max_len <= data.len().
            self.iovecs[i] =
                libc::iovec { iov_base: unsafe { base.add(i * self.max_len) }.cast(), iov_len: self.max_len };
            let h = &mut self.msgs[i].msg_hdr;
            h.msg_name = (&mut self.addrs[i] as *mut libc::sockaddr_storage).cast();
            h.msg_namelen = size_of::<libc::sockaddr_storage>() as libc::socklen_t;
            h.msg_iov = &mut self.iovecs[i];
            h.msg_iovlen = 1;
            // SAFETY: (i + 1) * CONTROL_WORDS <= control.len().
            h.msg_control = unsafe { control.add(i * CONTROL_WORDS) }.cast();
            h.msg_controllen = CONTROL_WORDS * size_of::<u64>();
            h.msg_flags = 0;
            self.msgs[i].msg_len = 0;
        }
        // SAFETY: n initialised headers pointing into live buffers owned by self.
        let r = unsafe {
            libc::recvmmsg(fd, self.msgs.as_mut_ptr(), n as libc::c_uint, libc::MSG_DONTWAIT, std::ptr::null_mut())
        };
        if r < 0 {
            let e = io::Error::last_os_error();
            return match e.kind() {
                io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted => Ok(0),
                _ => Err(e),
            };
        }
        Ok(r as usize)
    }

    /// Datagram i of the last recv: bytes, its address, truncated?
    fn get(&self, i: usize) -> (&[u8], &libc::sockaddr_storage, bool) {
        let len = (self.msgs[i].msg_len as usize).min(self.max_len);
        let start = i * self.max_len;
        let truncated = self.msgs[i].msg_hdr.msg_flags & libc::MSG_TRUNC != 0;
        (&self.data[start..start + len], &self.addrs[i], truncated)
    }

    /// The socket's cumulative drop count that datagram i of the last recv carried
    /// (SO_RXQ_OVFL); `None` when it carried none (the kernel omits a zero count).
    fn drop_count(&self, i: usize) -> Option<u32> {
        let h = &self.msgs[i].msg_hdr;
        // SAFETY: the header's control pointer and length were set by `recv` to this datagram's
        // slot of `control`, and the kernel wrote at most msg_controllen bytes there; the CMSG_*
        // helpers stay within msg_controllen.
        unsafe {
            let mut c = libc::CMSG_FIRSTHDR(h);
            while !c.is_null() {
                if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SO_RXQ_OVFL {
                    return Some(std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<u32>()));
                }
                c = libc::CMSG_NXTHDR(h, c);
            }
        }
        None
    }
}

/// Turns on SO_RXQ_OVFL: every datagram read carries the socket's cumulative drop count.
fn enable_drop_count(socket: &Socket) -> io::Result<()> {
    let on: libc::c_int = 1;
    // SAFETY: setsockopt with a valid int option on an open socket.
    let r = unsafe {
        libc::setsockopt(
            socket.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RXQ_OVFL,
            (&on as *const libc::c_int).cast(),
            size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if r < 0 { Err(io::Error::last_os_error()) } else { Ok(()) }
}

fn udp_source(ss: &libc::sockaddr_storage) -> Option<SocketAddr> {
    match ss.ss_family as libc::c_int {
        libc::AF_INET => {
            // SAFETY: the family says it is a sockaddr_in; storage is large and aligned enough.
            let a = unsafe { &*(ss as *const libc::sockaddr_storage).cast::<libc::sockaddr_in>() };
            Some(SocketAddr::V4(SocketAddrV4::new(
                Ipv4Addr::from(u32::from_be(a.sin_addr.s_addr)),
                u16::from_be(a.sin_port),
            )))
        }
        libc::AF_INET6 => {
            // SAFETY: as above, sockaddr_in6.
            let a = unsafe { &*(ss as *const libc::sockaddr_storage).cast::<libc::sockaddr_in6>() };
            Some(SocketAddr::V6(SocketAddrV6::new(
                Ipv6Addr::from(a.sin6_addr.s6_addr),
                u16::from_be(a.sin6_port),
                a.sin6_flowinfo,
                a.sin6_scope_id,
            )))
        }
        _ => None,
    }
}

fn packet_type(ss: &libc::sockaddr_storage) -> Option<u8> {
    if ss.ss_family as libc::c_int != libc::AF_PACKET {
        return None;
    }
    // SAFETY: the family says it is a sockaddr_ll.
    let a = unsafe { &*(ss as *const libc::sockaddr_storage).cast::<libc::sockaddr_ll>() };
    Some(a.sll_pkttype)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// The configured listen address (the socket itself is bound to every address on its port).
    Udp {
        listen: IpAddr,
    },
    Ethernet {
        ifindex: i32,
        ethertype: u16,
    },
}

/// One ingress socket with its preallocated batch buffers and source filter.
pub struct IngressSocket {
    socket: Socket,
    kind: Kind,
    filter: SourceFilter,
    batch: RecvBatch,
    rejected_total: u64,
    /// The newest SO_RXQ_OVFL count seen (the kernel's count wraps at 2^32).
    drop_count: u32,
    kernel_drops_total: u64,
}

impl std::fmt::Debug for IngressSocket {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IngressSocket").field("kind", &self.kind).field("filter", &self.filter).finish_non_exhaustive()
    }
}

/// Default datagrams per recvmmsg call.
pub const DEFAULT_BATCH: usize = 64;
/// Default buffer per datagram: a jumbo frame.
pub const DEFAULT_MAX_DATAGRAM: usize = 9216;

fn set_recv_buffer(socket: &Socket, bytes: usize) -> io::Result<()> {
    socket.set_recv_buffer_size(bytes)?;
    // Linux reports twice the value it granted; below the request means rmem_max capped it.
    if socket.recv_buffer_size()? < bytes {
        let v = bytes.min(i32::MAX as usize) as libc::c_int;
        // SAFETY: setsockopt with a valid int; failure (no CAP_NET_ADMIN) keeps the capped size.
        unsafe {
            libc::setsockopt(
                socket.as_raw_fd(),
                libc::SOL_SOCKET,
                SO_RCVBUFFORCE,
                (&v as *const libc::c_int).cast(),
                size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
    }
    Ok(())
}

/// The network interface that holds the local address `ip` (getifaddrs), or `None` when no
/// interface has it. Every address of 127.0.0.0/8 is the loopback interface's (the kernel answers
/// them all there, though it lists only 127.0.0.1).
pub fn interface_of(ip: IpAddr) -> io::Result<Option<String>> {
    let mut list: *mut libc::ifaddrs = std::ptr::null_mut();
    // SAFETY: getifaddrs fills `list` with a linked list that freeifaddrs releases below.
    if unsafe { libc::getifaddrs(&mut list) } != 0 {
        return Err(io::Error::last_os_error());
    }
    let mut found = None;
    let mut cur = list;
    while !cur.is_null() && found.is_none() {
        // SAFETY: `cur` is a node of the list getifaddrs returned; ifa_addr may be null.
        let ifa = unsafe { &*cur };
        if !ifa.ifa_addr.is_null() {
            // SAFETY: the family says which sockaddr it is; the pointer is valid for it.
            let addr = unsafe {
                match i32::from((*ifa.ifa_addr).sa_family) {
                    libc::AF_INET => {
                        let a = &*(ifa.ifa_addr as *const libc::sockaddr_in);
                        Some(IpAddr::V4(std::net::Ipv4Addr::from(u32::from_be(a.sin_addr.s_addr))))
                    }
                    libc::AF_INET6 => {
                        let a = &*(ifa.ifa_addr as *const libc::sockaddr_in6);
                        Some(IpAddr::V6(std::net::Ipv6Addr::from(a.sin6_addr.s6_addr)))
                    }
                    _ => None,
                }
            };
            let loopback_v4 = |a: IpAddr| a.is_ipv4() && a.is_loopback();
            if addr == Some(ip) || (loopback_v4(ip) && addr.is_some_and(loopback_v4)) {
                // SAFETY: ifa_name is a NUL-terminated string owned by the list.
                let label = unsafe { std::ffi::CStr::from_ptr(ifa.ifa_name) }.to_string_lossy().into_owned();
                // An alias label (`eth0:1`) names an address, not a device SO_BINDTODEVICE takes.
                found = Some(label.split(':').next().unwrap_or(&label).to_string());
            }
        }
        cur = ifa.ifa_next;
    }
    // SAFETY: the list came from getifaddrs and is not used after this.
    unsafe { libc::freeifaddrs(list) };
    Ok(found)
}

/// Index of a network interface.
pub fn interface_index(name: &str) -> io::Result<i32> {
    let c = CString::new(name).map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "interface name with NUL"))?;
    // SAFETY: valid C string.
    let i = unsafe { libc::if_nametoindex(c.as_ptr()) };
    if i == 0 {
        return Err(io::Error::new(io::ErrorKind::NotFound, format!("no network interface {name:?}")));
    }
    Ok(i as i32)
}

impl IngressSocket {
    /// Opens the socket `cfg` describes with `batch` buffers of `max_datagram` bytes.
    pub fn open(cfg: &SocketConfig, batch: usize, max_datagram: usize) -> io::Result<Self> {
        match cfg {
            SocketConfig::Udp { bind, interface, recv_buffer, source } => {
                Self::udp(*bind, interface.as_deref(), *recv_buffer, *source, batch, max_datagram)
            }
            SocketConfig::Ethernet { interface, ethertype, recv_buffer, source } => {
                Self::ethernet(interface, *ethertype, *recv_buffer, *source, batch, max_datagram)
            }
        }
    }

    /// A non-blocking UDP socket for the frames sent to `bind`. A box sends to the subnet's
    /// broadcast address until its first command (SPEC 2.1: after a reboot, too), and a socket
    /// bound to a unicast address never receives broadcasts: bound so, skind would not hear a
    /// rebooted box again. So an IPv4 socket binds `bind`'s port on every address, restricted
    /// (SO_BINDTODEVICE) to `interface`, or else to the interface that holds `bind`'s address:
    /// broadcasts on that network arrive, other networks' traffic does not, and a second skind
    /// (another arm) on the same port of another network binds its own. An address no interface
    /// holds is refused. Trust comes from the source filter. Where the device cannot be bound
    /// (no CAP_NET_RAW) the socket binds `bind` itself, with a warning: no broadcast then. IPv6
    /// has no broadcast: `bind` itself.
    pub fn udp(
        bind: SocketAddr,
        interface: Option<&str>,
        recv_buffer: usize,
        source: SourceFilter,
        batch: usize,
        max_datagram: usize,
    ) -> io::Result<Self> {
        let socket = Socket::new(Domain::for_address(bind), Type::DGRAM.cloexec(), Some(Protocol::UDP))?;
        set_recv_buffer(&socket, recv_buffer)?;
        enable_drop_count(&socket)?;
        socket.set_nonblocking(true)?;
        let device = match (interface, bind.ip()) {
            (Some(dev), _) => Some(dev.to_string()),
            (None, ip) if ip.is_unspecified() => None,
            (None, ip) => Some(interface_of(ip)?.ok_or_else(|| {
                io::Error::new(io::ErrorKind::AddrNotAvailable, format!("{ip} is not an address of this machine"))
            })?),
        };
        let mut target = bind;
        if let Some(dev) = &device {
            match socket.bind_device(Some(dev.as_bytes())) {
                Ok(()) if bind.is_ipv4() => {
                    target = SocketAddr::new(std::net::Ipv4Addr::UNSPECIFIED.into(), bind.port())
                }
                Ok(()) => {}
                // The configured interface is a requirement; the found one only a means.
                Err(e) if interface.is_some() => return Err(e),
                Err(e) => tracing::warn!(
                    "cannot bind the ingress socket to {dev} ({e}): bound to {bind} itself, so a box's broadcast \
                     before its first command (after a reboot) is not received; set [[skin.box]] interface"
                ),
            }
        }
        socket.bind(&target.into()).map_err(|e| {
            let how = match (&device, target == bind) {
                (Some(dev), false) => format!(" (port {} on every address of {dev})", bind.port()),
                _ => String::new(),
            };
            io::Error::new(e.kind(), format!("bind {bind}{how}: {e}"))
        })?;
        Ok(Self {
            socket,
            kind: Kind::Udp { listen: bind.ip() },
            filter: source,
            batch: RecvBatch::new(batch, max_datagram),
            rejected_total: 0,
            drop_count: 0,
            kernel_drops_total: 0,
        })
    }

    /// A non-blocking AF_PACKET socket for `ethertype` frames on `interface` ([`PacketSocket`]).
    pub fn ethernet(
        interface: &str,
        ethertype: u16,
        recv_buffer: usize,
        source: SourceFilter,
        batch: usize,
        max_frame: usize,
    ) -> io::Result<Self> {
        let PacketSocket { socket, ifindex, ethertype } = PacketSocket::open(interface, ethertype)?;
        set_recv_buffer(&socket, recv_buffer)?;
        enable_drop_count(&socket)?;
        Ok(Self {
            socket,
            kind: Kind::Ethernet { ifindex, ethertype },
            filter: source,
            batch: RecvBatch::new(batch, max_frame + ETH_HEADER_LEN),
            rejected_total: 0,
            drop_count: 0,
            kernel_drops_total: 0,
        })
    }

    /// The bound UDP address (`None` for Ethernet).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        match self.kind {
            // The configured address, with the port bound (an ephemeral one for port 0).
            Kind::Udp { listen } => {
                self.socket.local_addr().ok().and_then(|a| a.as_socket()).map(|a| SocketAddr::new(listen, a.port()))
            }
            Kind::Ethernet { .. } => None,
        }
    }

    /// The receive buffer the kernel granted [bytes, as reported by SO_RCVBUF].
    pub fn recv_buffer_size(&self) -> io::Result<usize> {
        self.socket.recv_buffer_size()
    }

    /// Datagrams from rejected sources since the socket was opened.
    pub fn rejected_total(&self) -> u64 {
        self.rejected_total
    }

    /// Datagrams the kernel dropped since the socket was opened, as far as the datagrams read so
    /// far told (see the module documentation).
    pub fn kernel_drops_total(&self) -> u64 {
        self.kernel_drops_total
    }

    pub fn filter(&self) -> SourceFilter {
        self.filter
    }

    /// The underlying socket (for options this type does not cover).
    pub fn socket(&self) -> &Socket {
        &self.socket
    }

    /// Receives one batch without blocking (`received == 0`: nothing was waiting) and hands each
    /// accepted datagram to `f`. One `recvmmsg` call; no allocation.
    pub fn recv_batch(&mut self, mut f: impl FnMut(&[u8], Source)) -> io::Result<BatchResult> {
        let n = self.batch.recv(self.socket.as_raw_fd())?;
        let mut res = BatchResult { received: n, ..BatchResult::default() };
        for i in 0..n {
            if let Some(count) = self.batch.drop_count(i) {
                // Cumulative and non-decreasing in queue order, modulo 2^32.
                let grew = count.wrapping_sub(self.drop_count);
                if grew != 0 && grew < 1 << 31 {
                    res.kernel_drops += u64::from(grew);
                    self.drop_count = count;
                }
            }
            let (bytes, addr, truncated) = self.batch.get(i);
            let (payload, source) = match self.kind {
                Kind::Udp { .. } => match udp_source(addr) {
                    Some(a) => (bytes, Source::Udp(a)),
                    None => {
                        res.malformed += 1;
                        continue;
                    }
                },
                Kind::Ethernet { .. } => {
                    if packet_type(addr) == Some(PACKET_OUTGOING) {
                        res.received -= 1;
                        continue;
                    }
                    if bytes.len() < ETH_HEADER_LEN {
                        res.malformed += 1;
                        continue;
                    }
                    let mut mac = [0u8; 6];
                    mac.copy_from_slice(&bytes[6..12]);
                    (&bytes[ETH_HEADER_LEN..], Source::Ethernet(mac))
                }
            };
            if !self.filter.accepts(&source) {
                res.rejected += 1;
                continue;
            }
            if truncated {
                res.malformed += 1;
                continue;
            }
            res.accepted += 1;
            res.bytes += payload.len();
            f(payload, source);
        }
        self.rejected_total += res.rejected as u64;
        self.kernel_drops_total += res.kernel_drops;
        Ok(res)
    }

    /// UDP: sends `buf` to `to` (COMMAND frames to a box).
    pub fn send_to(&self, buf: &[u8], to: SocketAddr) -> io::Result<usize> {
        self.socket.send_to(buf, &to.into())
    }

    /// Ethernet: sends one frame `dst | src | ethertype | payload` on the bound interface.
    pub fn send_frame(&self, dst: MacAddr, src: MacAddr, payload: &[u8]) -> io::Result<usize> {
        let Kind::Ethernet { ifindex, ethertype } = self.kind else {
            return Err(io::Error::new(io::ErrorKind::Unsupported, "send_frame on a UDP socket"));
        };
        send_ethernet(&self.socket, ifindex, dst, src, ethertype, payload)
    }
}

/// An AF_PACKET/SOCK_RAW socket for one EtherType, bound to one interface: non-blocking and
/// close-on-exec, its descriptor owned (a socket2 [`Socket`], closed when it drops). Needs
/// CAP_NET_RAW. The daemon's Ethernet ingress ([`IngressSocket::ethernet`]) and the skin
/// simulator's boxes are built on it.
#[derive(Debug)]
pub struct PacketSocket {
    socket: Socket,
    ifindex: i32,
    ethertype: u16,
}

impl PacketSocket {
    /// Opens the socket for `ethertype` frames and binds it to `interface`.
    pub fn open(interface: &str, ethertype: u16) -> io::Result<Self> {
        let ifindex = interface_index(interface)?;
        let proto = ethertype.to_be();
        let socket =
            Socket::new(Domain::PACKET, Type::RAW.nonblocking().cloexec(), Some(Protocol::from(i32::from(proto))))?;
        // SAFETY: sockaddr_ll is plain data.
        let mut sll: libc::sockaddr_ll = unsafe { zeroed() };
        sll.sll_family = libc::AF_PACKET as u16;
        sll.sll_protocol = proto;
        sll.sll_ifindex = ifindex;
        // SAFETY: valid sockaddr_ll of the given length, on an open socket.
        let r = unsafe {
            libc::bind(
                socket.as_raw_fd(),
                (&sll as *const libc::sockaddr_ll).cast(),
                size_of::<libc::sockaddr_ll>() as libc::socklen_t,
            )
        };
        if r < 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(Self { socket, ifindex, ethertype })
    }

    /// The underlying socket (for options this type does not cover).
    pub fn socket(&self) -> &Socket {
        &self.socket
    }

    pub fn ifindex(&self) -> i32 {
        self.ifindex
    }

    pub fn ethertype(&self) -> u16 {
        self.ethertype
    }

    /// Sends one frame `dst | src | ethertype | payload` on the bound interface.
    pub fn send_frame(&self, dst: MacAddr, src: MacAddr, payload: &[u8]) -> io::Result<usize> {
        send_ethernet(&self.socket, self.ifindex, dst, src, self.ethertype, payload)
    }

    /// Sends `frame`, a whole Ethernet frame (its header and any padding included), as it is.
    pub fn send_raw(&self, frame: &[u8]) -> io::Result<usize> {
        self.socket.send(frame)
    }

    /// Receives one frame (header included) into `buf` without blocking: its length (cut to
    /// `buf`) and whether this host sent it (PACKET_OUTGOING: on `lo` the frames sent come back
    /// so); `None` when none is waiting.
    pub fn recv_frame(&self, buf: &mut [u8]) -> io::Result<Option<(usize, bool)>> {
        // SAFETY: sockaddr_ll is plain data.
        let mut sll: libc::sockaddr_ll = unsafe { zeroed() };
        let mut len = size_of::<libc::sockaddr_ll>() as libc::socklen_t;
        // SAFETY: `buf` and `sll` are valid for writes of the lengths given, on an open socket.
        let n = unsafe {
            libc::recvfrom(
                self.socket.as_raw_fd(),
                buf.as_mut_ptr().cast(),
                buf.len(),
                libc::MSG_DONTWAIT,
                (&mut sll as *mut libc::sockaddr_ll).cast(),
                &mut len,
            )
        };
        if n < 0 {
            let e = io::Error::last_os_error();
            return if e.kind() == io::ErrorKind::WouldBlock { Ok(None) } else { Err(e) };
        }
        Ok(Some((n as usize, sll.sll_pkttype == PACKET_OUTGOING)))
    }
}

/// Sends one raw Ethernet frame `dst | src | ethertype | payload` on the AF_PACKET `socket`,
/// to interface `ifindex`.
pub fn send_ethernet(
    socket: &Socket,
    ifindex: i32,
    dst: MacAddr,
    src: MacAddr,
    ethertype: u16,
    payload: &[u8],
) -> io::Result<usize> {
    let mut frame = Vec::with_capacity(ETH_HEADER_LEN + payload.len());
    frame.extend_from_slice(&dst);
    frame.extend_from_slice(&src);
    frame.extend_from_slice(&ethertype.to_be_bytes());
    frame.extend_from_slice(payload);
    // SAFETY: sockaddr_ll is plain data.
    let mut sll: libc::sockaddr_ll = unsafe { zeroed() };
    sll.sll_family = libc::AF_PACKET as u16;
    sll.sll_protocol = ethertype.to_be();
    sll.sll_ifindex = ifindex;
    sll.sll_halen = 6;
    sll.sll_addr[..6].copy_from_slice(&dst);
    // SAFETY: valid buffer and address.
    let r = unsafe {
        libc::sendto(
            socket.as_raw_fd(),
            frame.as_ptr().cast(),
            frame.len(),
            0,
            (&sll as *const libc::sockaddr_ll).cast(),
            size_of::<libc::sockaddr_ll>() as libc::socklen_t,
        )
    };
    if r < 0 { Err(io::Error::last_os_error()) } else { Ok(r as usize) }
}

/// An [`IngressSocket`] registered with the tokio reactor.
pub struct AsyncIngress {
    fd: tokio::io::unix::AsyncFd<IngressSocketFd>,
}

/// Wrapper giving `AsyncFd` the raw fd.
struct IngressSocketFd(IngressSocket);

impl AsRawFd for IngressSocketFd {
    fn as_raw_fd(&self) -> RawFd {
        self.0.socket.as_raw_fd()
    }
}

impl AsyncIngress {
    /// Registers `socket` with the current tokio runtime (must be called inside one).
    pub fn new(socket: IngressSocket) -> io::Result<Self> {
        // SAFETY: the fd belongs to the Socket owned by the wrapper, which the AsyncFd owns; it
        // stays open and the same until the AsyncFd is dropped or `into_inner` returns it (this
        // type hands out no `&mut IngressSocket` through which it could be replaced).
        let fd = unsafe {
            tokio::io::unix::AsyncFd::register_with_interest(IngressSocketFd(socket), tokio::io::Interest::READABLE)
        };
        Ok(Self { fd: fd.map_err(|e| e.into_parts().1)? })
    }

    /// Waits until at least one datagram was received, then hands the batch to `f` as
    /// [`IngressSocket::recv_batch`] does.
    pub async fn recv(&mut self, mut f: impl FnMut(&[u8], Source)) -> io::Result<BatchResult> {
        loop {
            let mut guard = self.fd.readable_mut().await?;
            let r = guard.get_inner_mut().0.recv_batch(&mut f)?;
            if r.received == 0 {
                guard.clear_ready();
                continue;
            }
            return Ok(r);
        }
    }

    pub fn get_ref(&self) -> &IngressSocket {
        &self.fd.get_ref().0
    }

    pub fn into_inner(self) -> IngressSocket {
        self.fd.into_inner().0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn macs() {
        assert_eq!(parse_mac("02:00:5e:10:00:01").unwrap(), [2, 0, 0x5e, 0x10, 0, 1]);
        assert_eq!(parse_mac("02-00-5E-10-00-01").unwrap(), [2, 0, 0x5e, 0x10, 0, 1]);
        for bad in ["", "02:00:5e:10:00", "02:00:5e:10:00:01:02", "0g:00:00:00:00:00", "2:00:00:00:00:00"] {
            assert!(parse_mac(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn filter() {
        let a: SocketAddr = "127.0.0.1:5000".parse().unwrap();
        let b: SocketAddr = "127.0.0.2:5000".parse().unwrap();
        let mapped: SocketAddr = "[::ffff:127.0.0.1]:1".parse().unwrap();
        let f = SourceFilter::Ip("127.0.0.1".parse().unwrap());
        assert!(f.accepts(&Source::Udp(a)));
        assert!(f.accepts(&Source::Udp(mapped)));
        assert!(!f.accepts(&Source::Udp(b)));
        assert!(!f.accepts(&Source::Ethernet([0; 6])));
        let m = SourceFilter::Mac([1, 2, 3, 4, 5, 6]);
        assert!(m.accepts(&Source::Ethernet([1, 2, 3, 4, 5, 6])));
        assert!(!m.accepts(&Source::Ethernet([1, 2, 3, 4, 5, 7])));
        assert!(SourceFilter::Any.accepts(&Source::Udp(b)));
    }

    /// The AF_PACKET socket owns a non-blocking, close-on-exec descriptor (a child the daemon
    /// starts inherits no raw socket); an unknown interface is refused before any socket exists.
    #[test]
    fn a_packet_socket_is_non_blocking_and_close_on_exec() {
        let e = PacketSocket::open("no-such-if0", SKIN_ETHERTYPE).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::NotFound, "{e}");
        let p = match PacketSocket::open("lo", SKIN_ETHERTYPE) {
            Ok(p) => p,
            Err(e) if e.kind() == io::ErrorKind::PermissionDenied => {
                eprintln!("SKIPPED a_packet_socket_is_non_blocking_and_close_on_exec: AF_PACKET not permitted ({e})");
                return;
            }
            Err(e) => panic!("AF_PACKET socket on lo: {e}"),
        };
        assert!(p.socket().nonblocking().unwrap(), "non-blocking");
        // SAFETY: F_GETFD on a descriptor the socket owns.
        let flags = unsafe { libc::fcntl(p.socket().as_raw_fd(), libc::F_GETFD) };
        assert!(flags >= 0 && flags & libc::FD_CLOEXEC != 0, "close-on-exec: {flags:#x}");
        assert_eq!((p.ethertype(), p.ifindex()), (SKIN_ETHERTYPE, interface_index("lo").unwrap()));
    }

    #[test]
    fn config_from_box() {
        let mut b = InterfaceBox {
            id: 1,
            transport: Transport::Udp,
            listen: Some("127.0.0.1:7000".into()),
            source: "127.0.0.1".into(),
            command: None,
            interface: None,
            recv_buffer: 1 << 20,
        };
        assert_eq!(
            SocketConfig::from_box(&b).unwrap(),
            SocketConfig::Udp {
                bind: "127.0.0.1:7000".parse().unwrap(),
                interface: None,
                recv_buffer: 1 << 20,
                source: SourceFilter::Ip("127.0.0.1".parse().unwrap())
            }
        );
        b.source = "nonsense".into();
        assert!(matches!(SocketConfig::from_box(&b), Err(NetError::BadAddress(_))));
        b.transport = Transport::Ethernet;
        b.source = "02:00:00:00:00:01".into();
        assert_eq!(SocketConfig::from_box(&b), Err(NetError::Missing("skin.box.interface")));
        b.interface = Some("lo".into());
        assert!(matches!(
            SocketConfig::from_box(&b),
            Ok(SocketConfig::Ethernet { ethertype: SKIN_ETHERTYPE, source: SourceFilter::Mac([2, 0, 0, 0, 0, 1]), .. })
        ));
    }
}
