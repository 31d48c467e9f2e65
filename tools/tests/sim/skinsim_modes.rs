//! Data and event mode: determinism, idle silence, events only where touched, and zero-order-hold
//! reconstruction of data-mode values within the thresholds.

use crate::skinsim_common;

use std::collections::BTreeSet;

use skin_protocol::Record;
use skind::skin::SkinMode;
use skind_tools::skinsim::Outbox;
use skind_tools::skinsim::zoh::ZohDecoder;
use skinsim_common::*;

fn frames_of(mode: SkinMode, seed: u64, until_s: f64) -> Vec<(u64, Vec<u8>)> {
    let config = tomm();
    let mut s = sim(&config, scenario("paper-push"), mode, seed);
    let mut all = Vec::new();
    // Start inside the push so the frames carry contact, not only baselines.
    let mut out = Outbox::new();
    for k in 0..=((until_s / 0.004) as u64) {
        out.clear();
        s.step_scripted(4_000_000_000 + k * 4_000_000, &mut out);
        all.extend(out.iter().map(|(_, f)| (k, f.to_vec())));
    }
    all
}

#[test]
fn same_seed_and_scenario_give_byte_identical_frames() {
    for mode in [SkinMode::Data, SkinMode::Event] {
        let a = frames_of(mode, 42, 1.0);
        let b = frames_of(mode, 42, 1.0);
        assert!(a.len() > 100);
        assert_eq!(a, b, "{mode:?}");
        let c = frames_of(mode, 43, 1.0);
        assert_ne!(a, c, "another seed, other noise");
    }
}

#[test]
fn data_mode_packs_mtu_sized_frames_with_sequence_numbers() {
    let frames = frames_of(SkinMode::Data, 1, 0.1);
    let mut seq = None;
    let mut per_step = std::collections::BTreeMap::<u64, (usize, usize)>::new();
    for (k, f) in &frames {
        assert!(f.len() <= skin_protocol::MAX_FRAME_UDP);
        let (h, recs) = skin_protocol::decode(f).unwrap();
        if let Some(prev) = seq {
            assert_eq!(h.sequence, u32::wrapping_add(prev, 1));
        }
        seq = Some(h.sequence);
        assert_eq!(h.timestamp_ns, 4_000_000_000 + k * 4_000_000, "box timestamp = sampling instant");
        let e = per_step.entry(*k).or_default();
        e.0 += 1;
        e.1 += recs.filter(|r| matches!(r, Record::Data(_))).count();
    }
    // The first step also carries the start-up keyframe snapshot (253 x 22 bytes, 4 more frames).
    for (frames, data) in per_step.values().skip(1) {
        assert_eq!(*data, 253, "every cell once per 4 ms");
        assert!(*frames == 3 || *frames == 4, "253 records of 16 bytes: 90 + 90 + 73 (+ STATUS)");
    }
}

#[test]
fn event_mode_sends_only_heartbeats_when_idle() {
    let config = tomm();
    let mut s = sim(&config, scenario("idle"), SkinMode::Event, 9);
    let mut dec = ZohDecoder::new();
    let mut first = true;
    run(&mut s, 5.0, |_, out| {
        for (_, f) in out.iter() {
            if first {
                // The start-up keyframe snapshot gives the receiver every cell's values.
                let kf = skin_protocol::decode(f).unwrap().1.filter(|r| matches!(r, Record::Keyframe(_))).count();
                assert!(kf > 0);
            } else {
                dec.feed(f);
            }
        }
        if !out.is_empty() {
            first = false;
        }
    });
    assert_eq!(dec.events, 0);
    assert_eq!(dec.data, 0);
    assert_eq!(dec.heartbeat_only_frames, dec.frames, "heartbeats only");
    // SPEC.md 3.2: one STATUS per HEARTBEAT_PERIOD_MS (100 ms), 50 in 5 s; the daemon's
    // heartbeat timeout must cover two of them (tests/core/config.rs).
    assert_eq!(skin_protocol::HEARTBEAT_PERIOD_MS, 100);
    assert_eq!(dec.statuses.len() as u64, 5000 / skin_protocol::HEARTBEAT_PERIOD_MS, "one STATUS per 100 ms");
}

#[test]
fn a_stimulus_produces_events_on_the_touched_cells_only() {
    let config = tomm();
    let mut s = sim_at(&config, scenario("paper-push"), SkinMode::Event, 4, 50.0);
    let mut stimulated = BTreeSet::new();
    let mut with_events = BTreeSet::new();
    let mut out = Outbox::new();
    for k in 0..=650u64 {
        out.clear();
        s.step_scripted(k * 20_000_000, &mut out);
        for c in &config.skin().cells {
            let t = s.truth(c.id).unwrap();
            if t.proximity > 0.0 || t.force_n > 0.0 {
                stimulated.insert(c.id);
            }
        }
        for (_, f) in out.iter() {
            for r in skin_protocol::decode(f).unwrap().1 {
                if let Record::Event(e) = r {
                    with_events.insert(e.cell);
                }
            }
        }
    }
    assert!(with_events.len() >= 8, "{with_events:?}");
    assert!(with_events.is_subset(&stimulated), "events {with_events:?} outside stimulated {stimulated:?}");
    assert!(stimulated.len() < 60, "a local stimulus");
}

#[test]
fn zero_order_hold_of_the_event_stream_reproduces_data_mode_within_the_thresholds() {
    let config = tomm();
    let sc = scenario("paper-push");
    let mut data = sim_at(&config, sc.clone(), SkinMode::Data, 8, 50.0);
    let mut event = sim_at(&config, sc, SkinMode::Event, 8, 50.0);
    let th = event.sensor_model().thresholds;
    let mut dec = ZohDecoder::new();
    let (mut od, mut oe) = (Outbox::new(), Outbox::new());
    let mut compared = 0u64;
    let mut max_err = [0i32; 4];
    for k in 0..=650u64 {
        let t = k * 20_000_000;
        od.clear();
        oe.clear();
        data.step_scripted(t, &mut od);
        event.step_scripted(t, &mut oe);
        for (_, f) in oe.iter() {
            dec.feed(f);
        }
        for (_, f) in od.iter() {
            for r in skin_protocol::decode(f).unwrap().1 {
                let Record::Data(d) = r else { continue };
                let z = dec.cells[&d.cell];
                let errs = [
                    (0..3).map(|j| (i32::from(z.force[j]) - i32::from(d.force[j])).abs()).max().unwrap(),
                    (i32::from(z.proximity) - i32::from(d.proximity)).abs(),
                    (0..3).map(|j| (i32::from(z.accel[j]) - i32::from(d.accel[j])).abs()).max().unwrap(),
                    (0..2).map(|j| (i32::from(z.temperature[j]) - i32::from(d.temperature[j])).abs()).max().unwrap(),
                ];
                for m in 0..4 {
                    assert!(errs[m] <= i32::from(th[m]), "cell {} modality {m}: error {} > {}", d.cell, errs[m], th[m]);
                    max_err[m] = max_err[m].max(errs[m]);
                }
                compared += 1;
            }
        }
    }
    assert_eq!(compared, 651 * 253);
    assert!(dec.events > 500, "the push produced events");
    assert!(max_err[0] > 0 && max_err[1] > 0, "the hold really lags: {max_err:?}");
}

#[test]
fn periodic_keyframes_when_asked_for() {
    use skind_tools::skinsim::{SimOptions, SkinSim};
    let config = minimal();
    let opts =
        SimOptions { seed: 1, mode: Some(SkinMode::Event), keyframe_ns: Some(1_000_000_000), ..Default::default() };
    let mut s = SkinSim::new(&config, scenario("idle"), opts).unwrap();
    let mut snapshots = BTreeSet::new();
    let mut records = 0;
    run(&mut s, 3.0, |_, out| {
        for (_, f) in out.iter() {
            for r in skin_protocol::decode(f).unwrap().1 {
                if let Record::Keyframe(k) = r {
                    assert_eq!(k.cells_total, 4);
                    snapshots.insert(k.snapshot);
                    records += 1;
                }
            }
        }
    });
    // Start-up snapshot, then at 1, 2 and 3 s.
    assert_eq!(snapshots.into_iter().collect::<Vec<_>>(), vec![0, 1, 2, 3]);
    assert_eq!(records, 16);
}
