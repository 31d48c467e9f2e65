//! ur-sim against hand-built bytes from UR's guide (the examples in rtde.md), not our client.

use crate::common;

use std::time::Duration;

use common::*;
use skind_tools::ursim::Flavour;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;

async fn connect(sim: &skind_tools::ursim::UrSim) -> TcpStream {
    let s = TcpStream::connect(sim.rtde_addr()).await.unwrap();
    s.set_nodelay(true).unwrap();
    s
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn guide_example_bytes_v2_eseries() {
    let sim = sim(Flavour::ESeries).await;
    let mut s = connect(&sim).await;
    // V 2
    s.write_all(&hex("00 05 56 00 02")).await.unwrap();
    assert_eq!(read_packet(&mut s).await, hex("00 04 56 01"));
    // v (asked twice: both answered)
    for _ in 0..2 {
        s.write_all(&hex("00 03 76")).await.unwrap();
        assert_eq!(read_packet(&mut s).await, hex("00 13 76 00000005 0000000b 00000000 00000000"));
    }
    // O at 500 Hz, split one byte per write
    let mut o = hex("00 1d 4f 407f400000000000");
    o.extend_from_slice(b"timestamp,actual_q");
    write_split(&mut s, &o).await;
    let mut want = hex("00 13 4f 01");
    want.extend_from_slice(b"DOUBLE,VECTOR6D");
    assert_eq!(read_packet(&mut s).await, want);
    // I, then nothing unsolicited before S
    let mut i = hex("00 18 49");
    i.extend_from_slice(b"input_int_register_24");
    s.write_all(&i).await.unwrap();
    let mut want = hex("00 09 49 01");
    want.extend_from_slice(b"INT32");
    assert_eq!(read_packet(&mut s).await, want);
    expect_silence(&mut s, Duration::from_millis(150)).await;
    // S
    s.write_all(&hex("00 03 53")).await.unwrap();
    assert_eq!(read_packet(&mut s).await, hex("00 04 53 01"));
    // U: 60 bytes, recipe 1, timestamp from 40 s, one step (2 ms) per package
    let mut last: Option<f64> = None;
    for _ in 0..50 {
        let p = read_packet(&mut s).await;
        assert_eq!(&p[..4], &hex("00 3c 55 01")[..]);
        let t = f64::from_be_bytes(p[4..12].try_into().unwrap());
        assert!(t >= 40.0);
        if let Some(l) = last {
            assert!(((t - l) - 0.002f64).abs() < 1e-9, "step {}", t - l);
        }
        last = Some(t);
        let q0 = f64::from_be_bytes(p[12..20].try_into().unwrap());
        assert_eq!(q0, 0.0);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn v1_layout_and_batched_requests_cb3() {
    let sim = sim(Flavour::Cb3).await;
    let mut s = connect(&sim).await;
    // Everything in one write: V 1, v, O (v1: no frequency), S.
    let mut all = hex("00 05 56 00 01 00 03 76");
    all.extend(packet(b'O', b"timestamp,runtime_state,"));
    all.extend(hex("00 03 53"));
    s.write_all(&all).await.unwrap();
    assert_eq!(read_packet(&mut s).await, hex("00 04 56 01"));
    assert_eq!(read_packet(&mut s).await, hex("00 13 76 00000003 0000000f 00000007 00000000"));
    // v1 reply: no recipe id; the trailing comma is ignored.
    assert_eq!(read_packet(&mut s).await, packet(b'O', b"DOUBLE,UINT32"));
    assert_eq!(read_packet(&mut s).await, hex("00 04 53 01"));
    // v1 data: no recipe id: 3 + 8 + 4 bytes; CB3 at 125 Hz = 8 ms per package.
    let a = read_packet(&mut s).await;
    let b = read_packet(&mut s).await;
    assert_eq!(a.len(), 15);
    assert_eq!(a[2], b'U');
    let ta = f64::from_be_bytes(a[3..11].try_into().unwrap());
    let tb = f64::from_be_bytes(b[3..11].try_into().unwrap());
    assert!(((tb - ta) - 0.008f64).abs() < 1e-9);
    assert_eq!(u32::from_be_bytes(a[11..15].try_into().unwrap()), 1); // STOPPED
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unsupported_version_refused_and_decimation() {
    let sim = sim(Flavour::ESeries).await;
    let mut s = connect(&sim).await;
    s.write_all(&hex("00 05 56 00 03")).await.unwrap();
    assert_eq!(read_packet(&mut s).await, hex("00 04 56 00"));
    s.write_all(&hex("00 05 56 00 02")).await.unwrap();
    assert_eq!(read_packet(&mut s).await, hex("00 04 56 01"));
    // 125 Hz on an e-Series: every 4th cycle.
    let mut o = 125.0f64.to_be_bytes().to_vec();
    o.extend_from_slice(b"timestamp");
    s.write_all(&packet(b'O', &o)).await.unwrap();
    let r = read_packet(&mut s).await;
    assert_eq!(&r[3..], b"\x01DOUBLE");
    s.write_all(&hex("00 03 53")).await.unwrap();
    read_packet(&mut s).await;
    let t: Vec<f64> = futures_lite_collect(&mut s, 5)
        .await
        .iter()
        .map(|p| f64::from_be_bytes(p[4..12].try_into().unwrap()))
        .collect();
    for w in t.windows(2) {
        assert!(((w[1] - w[0]) - 0.008f64).abs() < 1e-9);
    }
    // P pauses the stream.
    s.write_all(&hex("00 03 50")).await.unwrap();
    loop {
        let p = read_packet(&mut s).await;
        if p[2] == b'P' {
            assert_eq!(p, hex("00 04 50 01"));
            break;
        }
    }
    expect_silence(&mut s, Duration::from_millis(100)).await;
}

async fn futures_lite_collect(s: &mut TcpStream, n: usize) -> Vec<Vec<u8>> {
    let mut v = Vec::new();
    for _ in 0..n {
        v.push(read_packet(s).await);
    }
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn not_found_does_not_stream_and_in_use_across_connections() {
    let sim = sim(Flavour::ESeries).await;
    let mut s = connect(&sim).await;
    s.write_all(&hex("00 05 56 00 02")).await.unwrap();
    read_packet(&mut s).await;
    let mut o = 500.0f64.to_be_bytes().to_vec();
    o.extend_from_slice(b"timestamp,no_such_variable");
    s.write_all(&packet(b'O', &o)).await.unwrap();
    let r = read_packet(&mut s).await;
    assert_eq!(&r[4..], b"DOUBLE,NOT_FOUND");
    s.write_all(&hex("00 03 53")).await.unwrap();
    assert_eq!(read_packet(&mut s).await, hex("00 04 53 00"));
    expect_silence(&mut s, Duration::from_millis(100)).await;

    // Input recipe ids 1, 2, 3 on this connection.
    for (k, name) in
        ["input_int_register_30", "input_double_register_30", "input_bit_registers0_to_31"].iter().enumerate()
    {
        s.write_all(&packet(b'I', name.as_bytes())).await.unwrap();
        let r = read_packet(&mut s).await;
        assert_eq!(r[3] as usize, k + 1, "{name}");
    }
    // Another connection, ids from 1 again: IN_USE for a held register (the refused recipe
    // takes id 1), a free one is fine.
    let mut s2 = connect(&sim).await;
    s2.write_all(&packet(b'I', b"input_int_register_30,input_int_register_31")).await.unwrap();
    let r = read_packet(&mut s2).await;
    assert_eq!(r[3], 1);
    assert_eq!(&r[4..], b"IN_USE,INT32");
    s2.write_all(&packet(b'I', b"input_int_register_31")).await.unwrap();
    let r = read_packet(&mut s2).await;
    assert_eq!(r[3], 2);
    assert_eq!(&r[4..], b"INT32");
    // Unknown input name.
    s2.write_all(&packet(b'I', b"actual_q")).await.unwrap();
    assert_eq!(&read_packet(&mut s2).await[4..], b"NOT_FOUND");
    // Closing the first connection releases its registers.
    drop(s);
    tokio::time::sleep(Duration::from_millis(200)).await;
    s2.write_all(&packet(b'I', b"input_int_register_30")).await.unwrap();
    assert_eq!(&read_packet(&mut s2).await[4..], b"INT32");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn inputs_before_start_keep_their_value() {
    let sim = sim(Flavour::ESeries).await;
    let mut s = connect(&sim).await;
    s.write_all(&hex("00 05 56 00 02")).await.unwrap();
    read_packet(&mut s).await;
    s.write_all(&packet(b'I', b"input_int_register_33,input_double_register_33")).await.unwrap();
    assert_eq!(read_packet(&mut s).await[3], 1);
    // U before S: recipe 1, INT32 77, DOUBLE 2.5.
    let mut u = vec![1u8];
    u.extend_from_slice(&77i32.to_be_bytes());
    u.extend_from_slice(&2.5f64.to_be_bytes());
    s.write_all(&packet(b'U', &u)).await.unwrap();
    let mut o = 10.0f64.to_be_bytes().to_vec();
    o.extend_from_slice(b"input_int_register_33,input_double_register_33,timestamp");
    s.write_all(&packet(b'O', &o)).await.unwrap();
    assert_eq!(&read_packet(&mut s).await[4..], b"INT32,DOUBLE,DOUBLE");
    s.write_all(&hex("00 03 53")).await.unwrap();
    read_packet(&mut s).await;
    for _ in 0..3 {
        let p = read_packet(&mut s).await;
        assert_eq!(i32::from_be_bytes(p[4..8].try_into().unwrap()), 77);
        assert_eq!(f64::from_be_bytes(p[8..16].try_into().unwrap()), 2.5);
    }
    // Fieldbus registers: a sim with a fieldbus answers IN_USE for 0-23.
    let mut cfg = skind_tools::ursim::SimConfig::loopback(Flavour::ESeries);
    cfg.fieldbus_registers = true;
    let fb = skind_tools::ursim::UrSim::start(cfg).await.unwrap();
    let mut s = connect(&fb).await;
    s.write_all(&packet(b'I', b"input_int_register_0,input_int_register_24")).await.unwrap();
    let r = read_packet(&mut s).await;
    assert_eq!(r[3], 1, "a refused recipe has its id too");
    assert_eq!(&r[4..], b"IN_USE,INT32");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_does_not_kill_the_server() {
    let sim = sim(Flavour::ESeries).await;
    let mut s = connect(&sim).await;
    // Unknown type, truncated body: skipped. A setup whose names are not UTF-8 is refused (v1:
    // no recipe id): its one name NOT_FOUND.
    s.write_all(&packet(b'x', b"zz")).await.unwrap();
    s.write_all(&packet(b'V', b"")).await.unwrap();
    s.write_all(&packet(b'O', &[0xff, 0xfe])).await.unwrap();
    s.write_all(&hex("00 03 76")).await.unwrap();
    assert_eq!(read_packet(&mut s).await, packet(b'O', b"NOT_FOUND"));
    assert_eq!(read_packet(&mut s).await[2], b'v');
    // A size below 3 desynchronises the stream: the connection is closed, the server lives on.
    s.write_all(&hex("00 01 56")).await.unwrap();
    let mut b = [0u8; 8];
    let n = tokio::time::timeout(Duration::from_secs(5), tokio::io::AsyncReadExt::read(&mut s, &mut b)).await.unwrap();
    assert!(matches!(n, Ok(0) | Err(_)));
    let mut s = connect(&sim).await;
    s.write_all(&hex("00 03 76")).await.unwrap();
    assert_eq!(read_packet(&mut s).await[2], b'v');
}

/// The controller's variable table as a real one has it: bit registers 0-63 exist only as the
/// 32-bit words (`input_bit_registers0_to_31`), and registers 24-47 only from controller 3.9 /
/// 5.3 on (a CB3 at 3.5 answers NOT_FOUND for skind's registers, as the robot would).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bit_registers_below_64_and_client_registers_on_old_controllers_are_not_found() {
    let sim = sim(Flavour::ESeries).await;
    let mut s = connect(&sim).await;
    s.write_all(&hex("00 05 56 00 02")).await.unwrap();
    read_packet(&mut s).await;
    s.write_all(&packet(b'I', b"input_bit_register_10,input_bit_register_64,input_bit_registers0_to_31"))
        .await
        .unwrap();
    assert_eq!(&read_packet(&mut s).await[4..], b"NOT_FOUND,BOOL,UINT32");

    let mut cfg = skind_tools::ursim::SimConfig::loopback(Flavour::Cb3);
    cfg.controller_version = Some(skind::rtde::ControllerVersion { major: 3, minor: 5, bugfix: 0, build: 0 });
    let old = skind_tools::ursim::UrSim::start(cfg).await.unwrap();
    let mut s = connect(&old).await;
    s.write_all(&hex("00 05 56 00 02")).await.unwrap();
    read_packet(&mut s).await;
    s.write_all(&packet(b'I', b"input_int_register_24,input_int_register_23")).await.unwrap();
    assert_eq!(&read_packet(&mut s).await[4..], b"NOT_FOUND,INT32");
    let mut o = 125.0f64.to_be_bytes().to_vec();
    o.extend_from_slice(b"timestamp,output_int_register_24");
    s.write_all(&packet(b'O', &o)).await.unwrap();
    assert_eq!(&read_packet(&mut s).await[4..], b"DOUBLE,NOT_FOUND");
}

/// V 2, accepted.
async fn protocol_v2(s: &mut TcpStream) {
    s.write_all(&hex("00 05 56 00 02")).await.unwrap();
    assert_eq!(read_packet(s).await, hex("00 04 56 01"));
}

/// Sends one input setup; returns the reply's recipe id and type list.
async fn setup_inputs(s: &mut TcpStream, names: &str) -> (u8, String) {
    s.write_all(&packet(b'I', names.as_bytes())).await.unwrap();
    let r = read_packet(s).await;
    assert_eq!(r[2], b'I', "{names}");
    (r[3], String::from_utf8(r[4..].to_vec()).unwrap())
}

/// Sends a v2 output setup at `hz`; returns the reply's recipe id and type list.
async fn setup_outputs(s: &mut TcpStream, hz: f64, names: &str) -> (u8, String) {
    let mut o = hz.to_be_bytes().to_vec();
    o.extend_from_slice(names.as_bytes());
    s.write_all(&packet(b'O', &o)).await.unwrap();
    let r = read_packet(s).await;
    assert_eq!(r[2], b'O', "{names}");
    (r[3], String::from_utf8(r[4..].to_vec()).unwrap())
}

/// Reads data packages until `done` holds for one (the stream's other packets are skipped);
/// returns its fields (after the recipe id).
async fn data_until(s: &mut TcpStream, done: impl Fn(&[u8]) -> bool) -> Vec<u8> {
    for _ in 0..5000 {
        let p = read_packet(s).await;
        if p[2] == b'U' && done(&p[4..]) {
            return p[4..].to_vec();
        }
    }
    panic!("no data package matched in 5000");
}

fn be_i32(b: &[u8], at: usize) -> i32 {
    i32::from_be_bytes(b[at..at + 4].try_into().unwrap())
}
fn be_f64(b: &[u8], at: usize) -> f64 {
    f64::from_be_bytes(b[at..at + 8].try_into().unwrap())
}

/// SDU's ur_rtde `RTDEIOInterface` (lower register range) sets up these 16 input recipes in this
/// order and then writes each with the id it hard-codes: 1, 2, ... 16 in request order. Every
/// recipe is accepted by a controller (the guide's table has every name), so every write lands
/// in the register or output it names.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn io_client_recipes_land_in_their_registers() {
    let sim = sim(Flavour::ESeries).await;
    let mut s = connect(&sim).await;
    protocol_v2(&mut s).await;
    let readback = "input_int_register_18,input_int_register_19,input_int_register_20,input_int_register_21,\
input_int_register_22,input_int_register_23,input_double_register_18,input_double_register_19,\
input_double_register_20,input_double_register_21,input_double_register_22,actual_digital_output_bits,\
target_speed_fraction,standard_analog_output0,standard_analog_output1,analog_io_types";
    let (id, types) = setup_outputs(&mut s, 500.0, readback).await;
    assert_eq!(id, 1);
    assert_eq!(
        types,
        "INT32,INT32,INT32,INT32,INT32,INT32,DOUBLE,DOUBLE,DOUBLE,DOUBLE,DOUBLE,UINT64,DOUBLE,DOUBLE,DOUBLE,UINT32"
    );

    let r23 = "input_int_register_23";
    let mut recipes: Vec<(String, &str)> = vec![
        (r23.to_string(), "INT32"),
        (format!("{r23},standard_digital_output_mask,standard_digital_output"), "INT32,UINT8,UINT8"),
        (format!("{r23},tool_digital_output_mask,tool_digital_output"), "INT32,UINT8,UINT8"),
        (format!("{r23},speed_slider_mask,speed_slider_fraction"), "INT32,UINT32,DOUBLE"),
        (
            format!(
                "{r23},standard_analog_output_mask,standard_analog_output_type,standard_analog_output_0,standard_analog_output_1"
            ),
            "INT32,UINT8,UINT8,DOUBLE,DOUBLE",
        ),
        (format!("{r23},configurable_digital_output_mask,configurable_digital_output"), "INT32,UINT8,UINT8"),
    ];
    recipes.extend((18..=22).map(|r| (format!("{r23},input_int_register_{r}"), "INT32,INT32")));
    recipes.extend((18..=22).map(|r| (format!("{r23},input_double_register_{r}"), "INT32,DOUBLE")));
    assert_eq!(recipes.len(), 16);
    for (k, (names, want)) in recipes.iter().enumerate() {
        assert_eq!(setup_inputs(&mut s, names).await, (k as u8 + 1, want.to_string()), "recipe {}: {names}", k + 1);
    }
    s.write_all(&hex("00 03 53")).await.unwrap();
    assert_eq!(read_packet(&mut s).await, hex("00 04 53 01"));

    // One package per recipe, with the id ur_rtde hard-codes; register 23 carries 100 + id.
    let mut all = Vec::new();
    for id in 1..=16u8 {
        let mut u = vec![id];
        u.extend_from_slice(&(100 + id as i32).to_be_bytes());
        match id {
            2 => u.extend_from_slice(&[0b0000_0101, 0b0000_0101]), // standard DO 0 and 2 on
            3 => u.extend_from_slice(&[0b10, 0b10]),               // tool DO 1 on
            4 => {
                u.extend_from_slice(&1u32.to_be_bytes());
                u.extend_from_slice(&0.25f64.to_be_bytes());
            }
            5 => {
                // Both analog outputs: 0 as voltage at ratio 0.5, 1 as current at ratio 0.25.
                u.extend_from_slice(&[0b11, 0b01]);
                u.extend_from_slice(&0.5f64.to_be_bytes());
                u.extend_from_slice(&0.25f64.to_be_bytes());
            }
            6 => u.extend_from_slice(&[0xf0, 0x30]), // configurable DO 4 and 5 on, 6 and 7 off
            7..=11 => u.extend_from_slice(&(1000 * (id as i32 + 11)).to_be_bytes()), // register id + 11
            _ => u.extend_from_slice(&(id as f64 + 6.5).to_be_bytes()), // register id + 6, + 0.5
        }
        all.extend(packet(b'U', &u));
    }
    // Last, recipe 1 alone with a marker: once it shows, every package before it was applied.
    let mut u = vec![1u8];
    u.extend_from_slice(&999i32.to_be_bytes());
    all.extend(packet(b'U', &u));
    s.write_all(&all).await.unwrap();
    let f = data_until(&mut s, |f| be_i32(f, 20) == 999).await;

    let ints: Vec<i32> = (0..5).map(|k| be_i32(&f, 4 * k)).collect();
    assert_eq!(ints, [18_000, 19_000, 20_000, 21_000, 22_000], "input_int_register_18..22");
    let doubles: Vec<f64> = (0..5).map(|k| be_f64(&f, 24 + 8 * k)).collect();
    assert_eq!(doubles, [18.5, 19.5, 20.5, 21.5, 22.5], "input_double_register_18..22");
    let bits = u64::from_be_bytes(f[64..72].try_into().unwrap());
    // Bits 0-7 standard, 8-15 configurable, 16-17 tool (the guide's actual_digital_output_bits).
    assert_eq!(bits, 0b10 << 16 | 0x30 << 8 | 0b0000_0101, "{bits:#x}");
    assert_eq!(be_f64(&f, 72), 0.25, "target_speed_fraction (the slider)");
    // Ratio 0.5 of 0-10 V; ratio 0.25 of 4-20 mA.
    assert_eq!(be_f64(&f, 80), 5.0);
    assert!((be_f64(&f, 88) - 0.008).abs() < 1e-12, "{}", be_f64(&f, 88));
    // analog_io_types bits 2-3: output 0 voltage, output 1 current.
    assert_eq!(u32::from_be_bytes(f[96..100].try_into().unwrap()) >> 2, 0b01);
}

/// A refused input setup (an unknown name, a register another client holds) consumes its recipe
/// id as an accepted one does: the recipes after it keep their request-order ids, and a
/// package sent to the refused id writes nothing.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refused_input_setup_keeps_the_later_recipe_ids() {
    let sim = sim(Flavour::ESeries).await;
    let mut holder = connect(&sim).await;
    protocol_v2(&mut holder).await;
    assert_eq!(setup_inputs(&mut holder, "input_int_register_40").await, (1, "INT32".into()));
    let mut u = vec![1u8];
    u.extend_from_slice(&400i32.to_be_bytes());
    holder.write_all(&packet(b'U', &u)).await.unwrap();

    let mut s = connect(&sim).await;
    protocol_v2(&mut s).await;
    let (_, types) = setup_outputs(
        &mut s,
        500.0,
        "input_int_register_30,input_int_register_31,input_int_register_32,input_int_register_40",
    )
    .await;
    assert_eq!(types, "INT32,INT32,INT32,INT32");
    assert_eq!(setup_inputs(&mut s, "input_int_register_30").await, (1, "INT32".into()));
    assert_eq!(setup_inputs(&mut s, "input_int_register_31,no_such_variable").await, (2, "INT32,NOT_FOUND".into()));
    assert_eq!(setup_inputs(&mut s, "input_int_register_40").await, (3, "IN_USE".into()));
    assert_eq!(setup_inputs(&mut s, "input_int_register_32").await, (4, "INT32".into()));
    s.write_all(&hex("00 03 53")).await.unwrap();
    assert_eq!(read_packet(&mut s).await, hex("00 04 53 01"));

    let mut all = Vec::new();
    for (id, v) in [(2u8, 5i32), (3, 6), (4, 44), (1, 33)] {
        let mut u = vec![id];
        u.extend_from_slice(&v.to_be_bytes());
        all.extend(packet(b'U', &u));
    }
    s.write_all(&all).await.unwrap();
    let f = data_until(&mut s, |f| be_i32(f, 0) == 33).await;
    let regs: Vec<i32> = (0..4).map(|k| be_i32(&f, 4 * k)).collect();
    assert_eq!(regs, [33, 0, 44, 400], "input_int_register_30, 31, 32, 40");
}

/// A setup request with more than the guide's 2048 bytes of names is answered, not ignored: every
/// name NOT_FOUND, the recipe refused (an input one still takes its id; an output one leaves
/// START refused).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_oversized_setup_is_refused_with_a_reply() {
    let sim = sim(Flavour::ESeries).await;
    let mut s = connect(&sim).await;
    protocol_v2(&mut s).await;
    let names = vec!["input_double_register_24"; 100].join(",");
    assert!(names.len() > 2048);
    let not_found = vec!["NOT_FOUND"; 100].join(",");
    assert_eq!(setup_inputs(&mut s, &names).await, (1, not_found.clone()));
    assert_eq!(setup_inputs(&mut s, "input_double_register_24").await, (2, "DOUBLE".into()));
    assert_eq!(setup_outputs(&mut s, 500.0, &names).await, (0, not_found));
    s.write_all(&hex("00 03 53")).await.unwrap();
    assert_eq!(read_packet(&mut s).await, hex("00 04 53 00"));
}

/// The guide's names ur-sim once lacked, with the guide's types.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_guide_table_names_have_their_types() {
    let sim = sim(Flavour::ESeries).await;
    let mut s = connect(&sim).await;
    protocol_v2(&mut s).await;
    let (id, types) = setup_outputs(
        &mut s,
        500.0,
        "actual_configurable_digital_input_bits,actual_configurable_digital_output_bits,encoder0_raw,encoder1_raw",
    )
    .await;
    assert_eq!((id, types.as_str()), (1, "UINT64,UINT64,INT32,INT32"));
    let (id, types) = setup_inputs(&mut s, "tool_digital_output_mask,tool_digital_output,external_force_torque").await;
    assert_eq!((id, types.as_str()), (1, "UINT8,UINT8,VECTOR6D"));
    // Input fields are written, not read: as outputs the controller does not know them.
    let (id, types) = setup_outputs(&mut s, 500.0, "timestamp,tool_digital_output_mask,speed_slider_fraction").await;
    assert_eq!((id, types.as_str()), (0, "DOUBLE,NOT_FOUND,NOT_FOUND"));
}
