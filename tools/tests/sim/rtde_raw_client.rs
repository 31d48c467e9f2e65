//! Our client against a hand-written controller that speaks raw bytes from UR's guide.

use crate::common;

use std::time::Duration;

use common::*;
use skind::rtde::{
    CommandMode, ProtocolVersion, RegisterLayout, RtdeError, RtdeSession, SessionConfig, VelocityCommand,
};
use tokio::io::AsyncWriteExt;
use tokio::net::{TcpListener, TcpStream};

const OUT_TYPES: &str = "DOUBLE,VECTOR6D,VECTOR6D,VECTOR6D,DOUBLE,INT32,INT32,UINT32,UINT32,INT32,INT32";
const OUT_NAMES: &str = "timestamp,actual_q,actual_qd,target_q,speed_scaling,robot_mode,safety_mode,\
safety_status_bits,runtime_state,output_int_register_24,output_int_register_25";
const IN_NAMES: &str = "input_double_register_24,input_double_register_25,input_double_register_26,\
input_double_register_27,input_double_register_28,input_double_register_29,input_double_register_30,\
input_int_register_24,input_int_register_25";
const IN_TYPES: &str = "DOUBLE,DOUBLE,DOUBLE,DOUBLE,DOUBLE,DOUBLE,DOUBLE,INT32,INT32";

fn cfg(port: u16) -> SessionConfig {
    SessionConfig {
        host: "127.0.0.1".into(),
        port,
        frequency: 500.0,
        layout: RegisterLayout::new(24, 24).unwrap(),
        connect_timeout: Duration::from_secs(5),
        stale_after: Duration::from_millis(300),
    }
}

fn state_fields(t: f64, q0: f64) -> Vec<u8> {
    let mut f = t.to_be_bytes().to_vec();
    for v in [q0, 0.0, 0.0, 0.0, 0.0, 0.0] {
        f.extend_from_slice(&v.to_be_bytes());
    }
    f.extend(std::iter::repeat_n(0u8, 96)); // actual_qd, target_q
    f.extend_from_slice(&1.0f64.to_be_bytes());
    for v in [7i32, 1, 1, 2, 5, 2] {
        f.extend_from_slice(&v.to_be_bytes());
    }
    f
}

/// Answers the handshake byte for byte as the guide's examples; `version_ok` for V 2,
/// `in_types` for the input setup reply.
async fn fake_controller(mut s: TcpStream, v2: bool, major: u32, in_types: &str) -> TcpStream {
    s.set_nodelay(true).unwrap();
    assert_eq!(read_packet(&mut s).await, hex("00 05 56 00 02"));
    if !v2 {
        s.write_all(&hex("00 04 56 00")).await.unwrap();
        assert_eq!(read_packet(&mut s).await, hex("00 05 56 00 01"));
    }
    s.write_all(&hex("00 04 56 01")).await.unwrap();
    assert_eq!(read_packet(&mut s).await, hex("00 03 76"));
    let mut v = hex("00 13 76");
    for x in [major, 11, 0, 0] {
        v.extend_from_slice(&x.to_be_bytes());
    }
    // A text message arrives before the answer: the client logs and skips it.
    let mut m = vec![5u8];
    m.extend_from_slice(b"hello");
    m.push(3);
    m.extend_from_slice(b"ctl");
    m.push(3);
    if v2 {
        s.write_all(&packet(b'M', &m)).await.unwrap();
    }
    s.write_all(&v).await.unwrap();
    let o = read_packet(&mut s).await;
    assert_eq!(o[2], b'O');
    let names = if v2 {
        let f = f64::from_be_bytes(o[3..11].try_into().unwrap());
        assert_eq!(f, if major >= 5 { 500.0 } else { 125.0 });
        &o[11..]
    } else {
        &o[3..]
    };
    assert_eq!(std::str::from_utf8(names).unwrap(), OUT_NAMES);
    let mut r = if v2 { vec![1u8] } else { vec![] };
    r.extend_from_slice(OUT_TYPES.as_bytes());
    s.write_all(&packet(b'O', &r)).await.unwrap();
    let i = read_packet(&mut s).await;
    assert_eq!(&i[3..], IN_NAMES.as_bytes());
    let ok = !in_types.contains("IN_USE") && !in_types.contains("NOT_FOUND");
    let mut r = vec![if ok { 1u8 } else { 0 }];
    r.extend_from_slice(in_types.as_bytes());
    s.write_all(&packet(b'I', &r)).await.unwrap();
    if !ok {
        return s;
    }
    assert_eq!(read_packet(&mut s).await, hex("00 03 53"));
    s.write_all(&hex("00 04 53 01")).await.unwrap();
    s
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn client_speaks_the_guide_v2() {
    let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = l.local_addr().unwrap().port();
    let server = tokio::spawn(async move {
        let (s, _) = l.accept().await.unwrap();
        let mut s = fake_controller(s, true, 5, IN_TYPES).await;
        // Two data packages in one write, a third split in two writes.
        let mut both = Vec::new();
        for k in 0..2 {
            let mut p = vec![1u8];
            p.extend(state_fields(40.0 + k as f64 * 0.002, 0.5 + k as f64));
            both.extend(packet(b'U', &p));
        }
        s.write_all(&both).await.unwrap();
        let mut p = vec![1u8];
        p.extend(state_fields(40.004, 2.5));
        let p = packet(b'U', &p);
        s.write_all(&p[..10]).await.unwrap();
        s.flush().await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
        s.write_all(&p[10..]).await.unwrap();
        // The command: 3 + 1 + 64 bytes.
        let u = read_packet(&mut s).await;
        assert_eq!(&u[..4], &hex("00 44 55 01")[..]);
        assert_eq!(f64::from_be_bytes(u[4..12].try_into().unwrap()), 0.25);
        assert_eq!(f64::from_be_bytes(u[52..60].try_into().unwrap()), 4.0);
        assert_eq!(i32::from_be_bytes(u[60..64].try_into().unwrap()), 17);
        assert_eq!(i32::from_be_bytes(u[64..68].try_into().unwrap()), 1);
        // Then go quiet: the client must report a stall.
        tokio::time::sleep(Duration::from_secs(1)).await;
    });
    let mut c = RtdeSession::connect(&cfg(port)).await.unwrap();
    assert_eq!(c.info.protocol, ProtocolVersion::V2);
    assert_eq!(c.info.controller.major, 5);
    assert_eq!(c.info.frequency, 500.0);
    for (k, q0) in [0.5, 1.5, 2.5].iter().enumerate() {
        let st = c.next_state().await.unwrap();
        assert_eq!(st.actual_q[0], *q0);
        assert!((st.timestamp - (40.0 + k as f64 * 0.002)).abs() < 1e-12);
        assert_eq!(st.robot_mode, 7);
        assert_eq!(st.runtime_state, 2);
        assert_eq!(st.program_counter, 5);
        assert_eq!(st.program_status, 2);
    }
    let cmd =
        VelocityCommand { qd: [0.25, 0.0, 0.0, 0.0, 0.0, 0.0], acceleration: 4.0, counter: 17, mode: CommandMode::Run };
    c.send(&cmd).await.unwrap();
    let e = c.next_state().await.unwrap_err();
    assert!(matches!(e, RtdeError::Stalled { .. }), "{e}");
    server.await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn client_falls_back_to_v1_on_a_cb3() {
    let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = l.local_addr().unwrap().port();
    let server = tokio::spawn(async move {
        let (s, _) = l.accept().await.unwrap();
        let mut s = fake_controller(s, false, 3, IN_TYPES).await;
        // v1 data: no recipe id.
        s.write_all(&packet(b'U', &state_fields(41.0, 0.125))).await.unwrap();
        // then close: the client reports it.
    });
    let mut c = RtdeSession::connect(&cfg(port)).await.unwrap();
    assert_eq!(c.info.protocol, ProtocolVersion::V1);
    assert_eq!(c.info.controller.major, 3);
    assert_eq!(c.info.frequency, 125.0);
    assert_eq!(c.next_state().await.unwrap().actual_q[0], 0.125);
    server.await.unwrap();
    let e = c.next_state().await.unwrap_err();
    assert!(matches!(e, RtdeError::Closed | RtdeError::Io(_)), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn in_use_and_not_found_are_clear() {
    for (types, want) in [
        ("DOUBLE,DOUBLE,DOUBLE,DOUBLE,DOUBLE,DOUBLE,DOUBLE,IN_USE,INT32", "in_use"),
        ("DOUBLE,DOUBLE,DOUBLE,DOUBLE,DOUBLE,DOUBLE,NOT_FOUND,INT32,INT32", "not_found"),
    ] {
        let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let port = l.local_addr().unwrap().port();
        let server = tokio::spawn(async move {
            let (s, _) = l.accept().await.unwrap();
            fake_controller(s, true, 5, types).await
        });
        let e = RtdeSession::connect(&cfg(port)).await.unwrap_err();
        let msg = e.to_string();
        match want {
            "in_use" => {
                assert!(matches!(&e, RtdeError::InUse { names } if names == &["input_int_register_24"]), "{e:?}");
                assert!(msg.contains("IN_USE") && msg.contains("fieldbus") && msg.contains("input_int_register_24"));
                assert!(e.is_retryable());
            }
            _ => {
                assert!(matches!(&e, RtdeError::NotFound { names } if names == &["input_double_register_30"]), "{e:?}");
                assert!(msg.contains("NOT_FOUND") && msg.contains("input_double_register_30"));
                assert!(!e.is_retryable());
            }
        }
        drop(server.await.unwrap());
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_from_the_controller_is_a_typed_error() {
    let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = l.local_addr().unwrap().port();
    let server = tokio::spawn(async move {
        let (mut s, _) = l.accept().await.unwrap();
        read_packet(&mut s).await;
        s.write_all(&hex("00 02 56")).await.unwrap();
        tokio::time::sleep(Duration::from_millis(500)).await;
    });
    let e = RtdeSession::connect(&cfg(port)).await.unwrap_err();
    assert!(matches!(e, RtdeError::Codec(_)), "{e:?}");
    server.await.unwrap();
    // Nobody listening: a Connect error naming the address.
    let e = RtdeSession::connect(&cfg(port)).await.unwrap_err();
    assert!(matches!(e, RtdeError::Connect { .. }), "{e:?}");
    assert!(e.to_string().contains(&format!("127.0.0.1:{port}")));
}

/// After one data package the controller sends only what is not a data package of our recipe:
/// a TEXT_MESSAGE every 20 ms, and every tenth a data package for recipe 2. Neither is a robot
/// state: `next_state` reports `Stalled` once `stale_after`
/// (300 ms here) has passed since the last data package, not only after a quiet socket.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn text_messages_without_data_are_a_stall() {
    let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = l.local_addr().unwrap().port();
    let server = tokio::spawn(async move {
        let (s, _) = l.accept().await.unwrap();
        let mut s = fake_controller(s, true, 5, IN_TYPES).await;
        let mut p = vec![1u8];
        p.extend(state_fields(40.0, 0.5));
        s.write_all(&packet(b'U', &p)).await.unwrap();
        // v2 TEXT_MESSAGE: len, message, len, source, level (2 warning).
        let mut m = vec![28u8];
        m.extend_from_slice(b"Pipeline producer overflowed");
        m.push(4);
        m.extend_from_slice(b"RTDE");
        m.push(2);
        let text = packet(b'M', &m);
        let mut other = vec![2u8];
        other.extend(state_fields(40.002, 9.0));
        let other = packet(b'U', &other);
        for k in 0..100 {
            let sent = match k % 10 {
                3 => s.write_all(&other).await,
                _ => s.write_all(&text).await,
            };
            if sent.is_err() {
                return;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    });
    let mut c = RtdeSession::connect(&cfg(port)).await.unwrap();
    assert_eq!(c.next_state().await.unwrap().actual_q[0], 0.5);
    let r = tokio::time::timeout(Duration::from_secs(2), c.next_state()).await;
    server.abort();
    match r {
        Ok(Err(RtdeError::Stalled { after })) => assert_eq!(after, Duration::from_millis(300)),
        Ok(other) => panic!("expected a stall, got {other:?}"),
        Err(_) => panic!("no data package for 2 s, yet next_state (stale_after 300 ms) never reported a stall"),
    }
}
