//! The ingress socket layer over loopback: UDP with recvmmsg batches and a source filter, the
//! tokio registration, and raw Ethernet (AF_PACKET, EtherType 0x88B5) on `lo`.

use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use skind::runtime::net::{
    AsyncIngress, BatchResult, IngressSocket, SKIN_ETHERTYPE, Source, SourceFilter, interface_index,
};

fn local_filter() -> SourceFilter {
    SourceFilter::Ip("127.0.0.1".parse().unwrap())
}

/// Receives until `want` datagrams were taken from the socket (bounded number of attempts).
fn collect(sock: &mut IngressSocket, want: usize) -> (Vec<(Vec<u8>, Source)>, BatchResult, usize) {
    let mut got = Vec::new();
    let mut total = BatchResult::default();
    let mut calls = 0;
    for _ in 0..2000 {
        if total.received >= want {
            break;
        }
        let r = sock.recv_batch(|b, s| got.push((b.to_vec(), s))).unwrap();
        if r.received == 0 {
            std::thread::sleep(Duration::from_millis(1));
            continue;
        }
        calls += 1;
        total.received += r.received;
        total.accepted += r.accepted;
        total.rejected += r.rejected;
        total.malformed += r.malformed;
        total.bytes += r.bytes;
        total.kernel_drops += r.kernel_drops;
    }
    (got, total, calls)
}

#[test]
fn udp_batches_and_rejects_foreign_sources() {
    // Batch of 4: 13 datagrams need at least 4 recvmmsg calls.
    let mut sock =
        IngressSocket::udp("127.0.0.1:0".parse().unwrap(), Some("lo"), 1 << 20, local_filter(), 4, 2048).unwrap();
    let addr = sock.local_addr().unwrap();
    assert!(sock.recv_buffer_size().unwrap() >= 1 << 20);
    assert_eq!(sock.recv_batch(|_, _| panic!("nothing sent yet")).unwrap().received, 0);

    let good = UdpSocket::bind("127.0.0.1:0").unwrap();
    let foreign = UdpSocket::bind("127.0.0.2:0").unwrap();
    for k in 0..10u8 {
        good.send_to(&[k; 100], addr).unwrap();
        if k % 3 == 0 {
            foreign.send_to(&[0xEE; 50], addr).unwrap();
        }
    }
    let (got, total, calls) = collect(&mut sock, 14);
    assert_eq!((total.received, total.accepted, total.rejected, total.malformed), (14, 10, 4, 0));
    assert_eq!(total.bytes, 1000);
    assert!(calls >= 4, "batches of at most 4: {calls} calls");
    assert_eq!(sock.rejected_total(), 4);
    for (k, (bytes, src)) in got.iter().enumerate() {
        assert_eq!(bytes, &vec![k as u8; 100], "order and contents");
        assert_eq!(*src, Source::Udp(good.local_addr().unwrap()));
    }
}

#[test]
fn udp_truncated_datagram_is_malformed() {
    let mut sock = IngressSocket::udp("127.0.0.1:0".parse().unwrap(), None, 1 << 16, local_filter(), 8, 256).unwrap();
    let addr = sock.local_addr().unwrap();
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    tx.send_to(&[1; 1000], addr).unwrap();
    tx.send_to(&[2; 200], addr).unwrap();
    let (got, total, _) = collect(&mut sock, 2);
    assert_eq!((total.received, total.accepted, total.malformed), (2, 1, 1));
    assert_eq!(got[0].0, vec![2; 200]);
}

/// Reads whatever is queued now (until a read finds nothing).
fn drain(sock: &mut IngressSocket) -> BatchResult {
    let mut total = BatchResult::default();
    loop {
        let r = sock.recv_batch(|_, _| {}).unwrap();
        if r.received == 0 {
            return total;
        }
        total.received += r.received;
        total.kernel_drops += r.kernel_drops;
    }
}

#[test]
fn udp_counts_the_datagrams_the_kernel_dropped() {
    // A receive buffer far too small for a burst of 300 datagrams.
    let mut sock = IngressSocket::udp("127.0.0.1:0".parse().unwrap(), None, 4096, local_filter(), 16, 2048).unwrap();
    let addr = sock.local_addr().unwrap();
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    for k in 0..300u16 {
        tx.send_to(&k.to_be_bytes().repeat(50), addr).unwrap();
    }
    let burst = drain(&mut sock);
    assert!(burst.received > 0 && burst.received < 300, "the buffer overflowed: {burst:?}");
    // Drops after the last queued datagram are told by the next one.
    tx.send_to(b"after", addr).unwrap();
    let (_, after, _) = collect(&mut sock, 1);
    assert_eq!(after.received, 1);
    let drops = burst.kernel_drops + after.kernel_drops;
    assert_eq!(burst.received as u64 + drops, 300, "every datagram read or counted as dropped");
    assert_eq!(sock.kernel_drops_total(), drops);
    // Nothing more is dropped: the next datagrams report no new drops.
    tx.send_to(b"calm", addr).unwrap();
    let (_, calm, _) = collect(&mut sock, 1);
    assert_eq!((calm.received, calm.kernel_drops), (1, 0));
}

#[test]
fn udp_with_tokio() {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let sock = IngressSocket::udp("127.0.0.1:0".parse().unwrap(), None, 1 << 16, local_filter(), 16, 2048).unwrap();
        let addr: SocketAddr = sock.local_addr().unwrap();
        let mut ingress = AsyncIngress::new(sock).unwrap();
        let sender = std::thread::spawn(move || {
            let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
            for k in 0..5u8 {
                std::thread::sleep(Duration::from_millis(2));
                tx.send_to(&[k; 10], addr).unwrap();
            }
        });
        let mut seen = Vec::new();
        while seen.len() < 5 {
            let r = tokio::time::timeout(Duration::from_secs(5), ingress.recv(|b, _| seen.push(b[0])))
                .await
                .expect("datagram within 5 s")
                .unwrap();
            assert!(r.received > 0);
        }
        sender.join().unwrap();
        assert_eq!(seen, vec![0, 1, 2, 3, 4]);
        assert_eq!(ingress.get_ref().rejected_total(), 0);
    });
}

const BOX_MAC: [u8; 6] = [0x02, 0x00, 0x5e, 0x10, 0x00, 0x01];

#[test]
fn ethernet_on_loopback() {
    // Root (or CAP_NET_RAW) is needed for AF_PACKET; say so plainly where it is missing.
    let rx = match IngressSocket::ethernet("lo", SKIN_ETHERTYPE, 1 << 20, SourceFilter::Mac(BOX_MAC), 8, 1500) {
        Ok(s) => s,
        Err(e) if e.kind() == std::io::ErrorKind::PermissionDenied => {
            eprintln!("SKIPPED ethernet_on_loopback: AF_PACKET not permitted ({e}); run as root or with CAP_NET_RAW");
            return;
        }
        Err(e) => panic!("AF_PACKET socket on lo: {e}"),
    };
    let mut rx = rx;
    assert!(interface_index("lo").unwrap() > 0);
    assert!(interface_index("no-such-if0").is_err());
    let tx = IngressSocket::ethernet("lo", SKIN_ETHERTYPE, 1 << 16, SourceFilter::Any, 1, 1500).unwrap();
    let other_type = IngressSocket::ethernet("lo", 0x88B6, 1 << 16, SourceFilter::Any, 1, 1500).unwrap();
    let foreign_mac = [0x02, 0, 0, 0, 0, 0x99];
    for k in 0..6u8 {
        tx.send_frame([0; 6], BOX_MAC, &[k; 60]).unwrap();
    }
    tx.send_frame([0; 6], foreign_mac, &[0xEE; 60]).unwrap();
    other_type.send_frame([0; 6], BOX_MAC, &[0xDD; 60]).unwrap();
    tx.send_frame([0; 6], BOX_MAC, &[6; 60]).unwrap();
    let (got, total, _) = collect(&mut rx, 8);
    assert_eq!((total.received, total.accepted, total.rejected, total.malformed), (8, 7, 1, 0), "{got:?}");
    for (k, (payload, src)) in got.iter().enumerate() {
        assert_eq!(payload, &vec![k as u8; 60], "payload after the 14-byte header, in order");
        assert_eq!(*src, Source::Ethernet(BOX_MAC));
    }
    // The 0x88B6 frame never reached the 0x88B5 socket.
    std::thread::sleep(Duration::from_millis(20));
    assert_eq!(rx.recv_batch(|b, _| panic!("unexpected frame {b:?}")).unwrap().received, 0);
    assert!(tx.send_to(&[0], "127.0.0.1:9".parse().unwrap()).is_err(), "no UDP send on a packet socket");

    // A burst into a tiny receive buffer: what was not read was counted as dropped. (On lo a
    // packet socket also queues the host's outgoing copy of each frame, which it skips: the
    // drops count copies of both kinds, so only the sum's lower bound is exact.)
    let mut small = IngressSocket::ethernet("lo", SKIN_ETHERTYPE, 4096, SourceFilter::Mac(BOX_MAC), 16, 1500).unwrap();
    for k in 0..300u16 {
        tx.send_frame([0; 6], BOX_MAC, &k.to_be_bytes().repeat(30)).unwrap();
    }
    let burst = drain(&mut small);
    tx.send_frame([0; 6], BOX_MAC, &[7; 60]).unwrap();
    let (_, after, _) = collect(&mut small, 1);
    let drops = burst.kernel_drops + after.kernel_drops;
    assert!(burst.received < 300 && drops > 0, "{burst:?} {after:?}");
    assert!(burst.received as u64 + drops >= 300, "every frame read or counted: {burst:?}, {drops} drops");
    assert_eq!(small.kernel_drops_total(), drops);
}

/// The UDP ingress socket on 127.0.0.1: bound to lo (the interface that holds the address) on
/// every address of its port, so a broadcast to 127.255.255.255 arrives (a box broadcasts until
/// its first command, SPEC 2.1); `local_addr` is the configured address; an address no
/// interface holds is refused by name.
#[test]
fn udp_ingress_hears_the_broadcast_of_its_network_and_refuses_a_foreign_address() {
    for lo in ["127.0.0.1", "127.0.0.2"] {
        assert_eq!(skind::runtime::net::interface_of(lo.parse().unwrap()).unwrap().as_deref(), Some("lo"), "{lo}");
    }
    let mut sock =
        IngressSocket::udp("127.0.0.1:0".parse().unwrap(), None, 1 << 16, local_filter(), 8, 1500).expect("bind");
    let addr = sock.local_addr().unwrap();
    assert_eq!(addr.ip().to_string(), "127.0.0.1");
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    tx.set_broadcast(true).unwrap();
    tx.send_to(b"broadcast", ("127.255.255.255", addr.port())).unwrap();
    tx.send_to(b"unicast", addr).unwrap();
    let (got, _, _) = collect(&mut sock, 2);
    let payloads: Vec<&[u8]> = got.iter().map(|(b, _)| b.as_slice()).collect();
    assert_eq!(payloads, [b"broadcast".as_slice(), b"unicast".as_slice()]);

    let e = IngressSocket::udp("192.0.2.77:50100".parse().unwrap(), None, 1 << 16, local_filter(), 8, 1500)
        .expect_err("TEST-NET-1 is no address of this machine");
    assert!(e.to_string().contains("192.0.2.77 is not an address of this machine"), "{e}");
}
