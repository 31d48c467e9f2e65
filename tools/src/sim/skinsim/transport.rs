//! Sockets of the simulated boxes: UDP (one socket per box, bound to the box's command address,
//! sending to the PC's ingress address) or raw Ethernet (the daemon's own AF_PACKET socket,
//! [`skind::runtime::net::PacketSocket`], on a named interface, `lo` included, EtherType 0x88B5;
//! needs CAP_NET_RAW). Both are non-blocking: the runner polls them.

use std::io;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};

use skin_protocol::ethernet::{self, EthernetHeader};
use skind::runtime::net;
use skind::skin::InterfaceBox;

/// Where and how frames go.
pub enum Transport {
    Udp(Vec<UdpBox>),
    Ethernet(BoxesSocket),
}

/// One box's UDP socket.
pub struct UdpBox {
    pub box_id: u16,
    pub socket: UdpSocket,
    pub dest: SocketAddr,
    /// SPEC 2.1's default addressing: until the box's first COMMAND frame, `dest` is the subnet's
    /// broadcast address; the first command's source address (with this port) replaces it.
    pub awaiting_command: bool,
}

/// The broadcast address a box at default settings sends to before its first command: the /24
/// of `ip` (SPEC 2.1: 192.168.0.255), or 127.255.255.255 on loopback.
pub fn broadcast_of(ip: std::net::IpAddr) -> Option<std::net::Ipv4Addr> {
    match ip {
        std::net::IpAddr::V4(v4) if v4.is_loopback() => Some(std::net::Ipv4Addr::new(127, 255, 255, 255)),
        std::net::IpAddr::V4(v4) => {
            let [a, b, c, _] = v4.octets();
            Some(std::net::Ipv4Addr::new(a, b, c, 255))
        }
        std::net::IpAddr::V6(_) => None,
    }
}

/// A COMMAND frame's first bytes: magic "SK" and the COMMAND flag (SPEC 3.1).
fn is_command_frame(frame: &[u8]) -> bool {
    frame.len() >= 20 && frame[..2] == *b"SK" && frame[3] & 1 != 0
}

/// Where a received COMMAND frame came from; its ACKs go back there (SPEC.md 2.1, 2.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Peer {
    Udp(SocketAddr),
    Mac([u8; 6]),
}

/// Resolve `HOST:PORT`.
pub fn resolve(addr: &str) -> io::Result<SocketAddr> {
    addr.to_socket_addrs()?
        .next()
        .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, format!("{addr}: no address")))
}

impl Transport {
    /// UDP sockets for `boxes`: each binds its `command` address (127.0.0.1:0 when none) and sends to
    /// `dest`, else to its `listen` address (the daemon's ingress).
    pub fn udp(boxes: &[InterfaceBox], dest: Option<SocketAddr>) -> io::Result<Transport> {
        let mut out = Vec::new();
        for b in boxes {
            let bind = match &b.command {
                Some(a) => resolve(a)?,
                None => resolve("127.0.0.1:0")?,
            };
            let dest = match (dest, &b.listen) {
                (Some(d), _) => d,
                (None, Some(l)) => resolve(l)?,
                (None, None) => {
                    return Err(io::Error::new(
                        io::ErrorKind::InvalidInput,
                        format!("box {}: no listen address in the config and no --dest", b.id),
                    ));
                }
            };
            let socket = UdpSocket::bind(bind)
                .map_err(|e| io::Error::new(e.kind(), format!("box {}: cannot bind {bind}: {e}", b.id)))?;
            socket.set_nonblocking(true)?;
            out.push(UdpBox { box_id: b.id, socket, dest, awaiting_command: false });
        }
        Ok(Transport::Udp(out))
    }

    /// Boxes at their default addressing (SPEC 2.1): each sends to the broadcast address of its
    /// destination's subnet, on the destination's port, until its first COMMAND frame; then to
    /// that frame's source address (on the same port: a real box's default is 50100, the port a
    /// loopback test gives the daemon stands in for it). Without this, every box here sent unicast
    /// from its first frame on, and nothing showed whether the PC hears a rebooted box.
    pub fn broadcast_until_command(&mut self) -> io::Result<()> {
        if let Transport::Udp(boxes) = self {
            for b in boxes.iter_mut() {
                let Some(bcast) = broadcast_of(b.dest.ip()) else {
                    return Err(io::Error::new(io::ErrorKind::InvalidInput, "broadcast addressing needs IPv4"));
                };
                b.socket.set_broadcast(true)?;
                b.dest = SocketAddr::new(bcast.into(), b.dest.port());
                b.awaiting_command = true;
            }
        }
        Ok(())
    }

    /// A raw-Ethernet socket on `interface` for `boxes` (source MAC of each box: its `source` when
    /// that is a MAC, else 02:00:00:00:<box id>), sending to `dest_mac`.
    pub fn ethernet(interface: &str, boxes: &[InterfaceBox], dest_mac: [u8; 6]) -> io::Result<Transport> {
        let macs =
            boxes.iter().map(|b| (b.id, net::parse_mac(&b.source).unwrap_or_else(|_| default_mac(b.id)))).collect();
        Ok(Transport::Ethernet(BoxesSocket::open(interface, macs, dest_mac)?))
    }

    /// Send one frame of box `box_id`. Errors are returned (the runner counts them).
    pub fn send(&mut self, box_id: u16, frame: &[u8]) -> io::Result<()> {
        match self {
            Transport::Udp(boxes) => match boxes.iter().find(|b| b.box_id == box_id) {
                Some(b) => b.socket.send_to(frame, b.dest).map(|_| ()),
                None => Err(io::Error::new(io::ErrorKind::NotFound, format!("no socket for box {box_id}"))),
            },
            Transport::Ethernet(p) => p.send(box_id, frame),
        }
    }

    /// Send one frame of box `box_id` to `peer` (ACKs answer the sender of the COMMAND).
    pub fn send_to(&mut self, box_id: u16, frame: &[u8], peer: Peer) -> io::Result<()> {
        match (self, peer) {
            (Transport::Udp(boxes), Peer::Udp(addr)) => match boxes.iter().find(|b| b.box_id == box_id) {
                Some(b) => b.socket.send_to(frame, addr).map(|_| ()),
                None => Err(io::Error::new(io::ErrorKind::NotFound, format!("no socket for box {box_id}"))),
            },
            (Transport::Ethernet(p), Peer::Mac(mac)) => p.send_mac(box_id, frame, mac),
            (t, _) => t.send(box_id, frame),
        }
    }

    /// Next received COMMAND candidate frame, if any: copies it into `buf`, returns its length, its
    /// sender and the box whose socket received it (None: the shared raw-Ethernet socket).
    pub fn recv(&mut self, buf: &mut [u8]) -> io::Result<Option<(usize, Peer, Option<u16>)>> {
        match self {
            Transport::Udp(boxes) => {
                for b in boxes.iter_mut() {
                    match b.socket.recv_from(buf) {
                        Ok((n, from)) => {
                            if b.awaiting_command && is_command_frame(&buf[..n]) {
                                b.dest = SocketAddr::new(from.ip(), b.dest.port());
                                b.awaiting_command = false;
                            }
                            return Ok(Some((n, Peer::Udp(from), Some(b.box_id))));
                        }
                        Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                        Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {}
                        Err(e) => return Err(e),
                    }
                }
                Ok(None)
            }
            Transport::Ethernet(p) => Ok(p.recv(buf)?.map(|(n, peer)| (n, peer, None))),
        }
    }

    /// Bytes a frame of `len` takes below the skin protocol (UDP+IPv4 headers, or the Ethernet
    /// header and padding), for traffic figures.
    pub fn overhead(&self, len: usize) -> usize {
        match self {
            Transport::Udp(_) => 28,
            Transport::Ethernet(_) => ethernet::HEADER_LEN + ethernet::MIN_FRAME_LEN.saturating_sub(len + 14),
        }
    }
}

/// Locally administered MAC for box `id`.
pub fn default_mac(id: u16) -> [u8; 6] {
    let [h, l] = id.to_be_bytes();
    [0x02, 0x00, 0x00, 0x00, h, l]
}

/// The simulated boxes' shared raw-Ethernet socket: the daemon's [`net::PacketSocket`] for
/// EtherType 0x88B5 on one interface, each box's source MAC, and where frames go.
pub struct BoxesSocket {
    socket: net::PacketSocket,
    macs: Vec<(u16, [u8; 6])>,
    dest_mac: [u8; 6],
    frame: Vec<u8>,
}

impl BoxesSocket {
    fn open(interface: &str, macs: Vec<(u16, [u8; 6])>, dest_mac: [u8; 6]) -> io::Result<BoxesSocket> {
        let socket = net::PacketSocket::open(interface, skin_protocol::ETHERTYPE).map_err(|e| {
            io::Error::new(e.kind(), format!("AF_PACKET socket on {interface} (needs CAP_NET_RAW / root): {e}"))
        })?;
        Ok(BoxesSocket { socket, macs, dest_mac, frame: Vec::with_capacity(1514) })
    }

    fn send(&mut self, box_id: u16, payload: &[u8]) -> io::Result<()> {
        self.send_mac(box_id, payload, self.dest_mac)
    }

    fn send_mac(&mut self, box_id: u16, payload: &[u8], dest_mac: [u8; 6]) -> io::Result<()> {
        let src = self.macs.iter().find(|(b, _)| *b == box_id).map_or(default_mac(box_id), |(_, m)| *m);
        self.frame.clear();
        self.frame.resize(ethernet::HEADER_LEN, 0);
        let _ = EthernetHeader::skin(dest_mac, src).emit(&mut self.frame);
        self.frame.extend_from_slice(payload);
        if self.frame.len() < ethernet::MIN_FRAME_LEN {
            self.frame.resize(ethernet::MIN_FRAME_LEN, 0);
        }
        self.socket.send_raw(&self.frame).map(|_| ())
    }

    fn recv(&mut self, buf: &mut [u8]) -> io::Result<Option<(usize, Peer)>> {
        let mut raw = [0u8; 2048];
        // Our own frames come back on `lo` as outgoing packets: skipped.
        while let Some((n, outgoing)) = self.socket.recv_frame(&mut raw)? {
            if outgoing {
                continue;
            }
            let frame = &raw[..n];
            let Ok((eth, payload)) = ethernet::split(frame) else { continue };
            // On `lo` our own frames also come back as incoming ones; on a shared segment other
            // boxes' upstream frames pass by. Only COMMAND frames addressed to us (or broadcast)
            // from someone else are for the box.
            let from_us = self.macs.iter().any(|(_, m)| *m == eth.src);
            let to_us = eth.dst == [0xFF; 6] || self.macs.iter().any(|(_, m)| *m == eth.dst);
            let command = payload.get(3).is_some_and(|f| f & skin_protocol::Flags::COMMAND.0 != 0);
            if from_us || !to_us || !command {
                continue;
            }
            let k = payload.len().min(buf.len());
            buf[..k].copy_from_slice(&payload[..k]);
            return Ok(Some((k, Peer::Mac(eth.src))));
        }
        Ok(None)
    }
}
