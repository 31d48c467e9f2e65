//! The shipped scenarios behave as documented: paper-push follows Table I of the first paper.

use crate::skinsim_common;

use std::collections::BTreeSet;

use skin_protocol::Record;
use skind::skin::SkinMode;
use skinsim_common::*;

#[derive(Debug, Default, Clone)]
struct PhaseFigures {
    max_active: usize,
    min_active: usize,
    event_records: u64,
    frames: u64,
    bytes: u64,
}

/// Per phase of the scenario: active cells (Alg. 1 on data-mode values) and event-mode traffic,
/// measured inside each phase with 0.1 s margins at its ends.
fn paper_push_figures() -> Vec<(String, PhaseFigures)> {
    let config = tomm();
    let sc = scenario("paper-push");
    let phases = sc.phases.clone();
    let mut figs: Vec<PhaseFigures> =
        phases.iter().map(|_| PhaseFigures { min_active: usize::MAX, ..Default::default() }).collect();
    let inside = |t: f64| phases.iter().position(|p| t >= p.start + 0.1 && t < p.end - 0.1);
    let mut data = sim_at(&config, sc.clone(), SkinMode::Data, 7, 50.0);
    run(&mut data, 13.0, |t, out| {
        let Some(k) = inside(t as f64 * 1e-9) else { return };
        let mut active = 0;
        for (_, f) in out.iter() {
            for r in skin_protocol::decode(f).unwrap().1 {
                if let Record::Data(s) = r
                    && f_z(&config, &s) > 0.0
                {
                    active += 1;
                }
            }
        }
        figs[k].max_active = figs[k].max_active.max(active);
        figs[k].min_active = figs[k].min_active.min(active);
    });
    let mut event = sim_at(&config, sc, SkinMode::Event, 7, 50.0);
    run(&mut event, 13.0, |t, out| {
        let Some(k) = inside(t as f64 * 1e-9) else { return };
        for (_, f) in out.iter() {
            figs[k].frames += 1;
            figs[k].bytes += f.len() as u64;
            figs[k].event_records +=
                skin_protocol::decode(f).unwrap().1.filter(|r| matches!(r, Record::Event(_))).count() as u64;
        }
    });
    phases.iter().map(|p| p.name.clone()).zip(figs).collect()
}

#[test]
fn paper_push_follows_table_one() {
    let figs = paper_push_figures();
    for (name, f) in &figs {
        println!(
            "phase {name:>3}: active cells {}..={}, event records {}, frames {}, bytes {}",
            f.min_active, f.max_active, f.event_records, f.frames, f.bytes
        );
    }
    let get = |n: &str| figs.iter().find(|(name, _)| name == n).map(|(_, f)| f.clone()).unwrap();
    let (i, ii, iii, iv, v, vi) = (get("I"), get("II"), get("III"), get("IV"), get("V"), get("VI"));
    // Table I, event rows: network traffic / active skin cells.
    assert_eq!((i.event_records, i.max_active), (0, 0), "I: no traffic but heartbeats, no active cell");
    assert!(ii.event_records > 0 && ii.max_active == 0, "II: traffic, no active cell");
    assert!(iii.event_records > 0 && iii.max_active > 1, "III: traffic, active cells (more than one)");
    assert!(iv.event_records > 0 && iv.min_active > 0 && iv.max_active < iii.max_active, "IV: fewer active cells");
    assert!(v.event_records > 0 && v.max_active == 0, "V: traffic, no active cell");
    assert_eq!((vi.event_records, vi.max_active), (0, 0), "VI: no traffic but heartbeats");
}

#[test]
fn paper_push_touches_only_the_forearm() {
    let config = tomm();
    let mut s = sim_at(&config, scenario("paper-push"), SkinMode::Event, 3, 50.0);
    let mut touched = BTreeSet::new();
    run(&mut s, 13.0, |_, out| {
        for (_, f) in out.iter() {
            for r in skin_protocol::decode(f).unwrap().1 {
                if let Record::Event(e) = r {
                    touched.insert(e.cell);
                }
            }
        }
    });
    assert!(!touched.is_empty());
    for id in &touched {
        let cell = config.skin().cells.iter().find(|c| c.id == *id).unwrap();
        assert_eq!(cell.link, 3, "cell {id} is not on the forearm");
    }
}

#[test]
fn multi_contact_touches_two_links_at_once() {
    let config = tomm();
    let mut s = sim(&config, scenario("multi-contact"), SkinMode::Data, 3);
    let mut links_at_3s = BTreeSet::new();
    run(&mut s, 3.0, |t, out| {
        if t != 3_000_000_000 {
            return;
        }
        for (_, f) in out.iter() {
            for r in skin_protocol::decode(f).unwrap().1 {
                if let Record::Data(d) = r
                    && f_z(&config, &d) > 0.0
                {
                    links_at_3s.insert(config.skin().cells.iter().find(|c| c.id == d.cell).unwrap().link);
                }
            }
        }
    });
    assert_eq!(links_at_3s.into_iter().collect::<Vec<_>>(), vec![2, 3]);
}

#[test]
fn full_body_stress_makes_every_cell_active_and_send_events() {
    let config = tomm();
    let mut s = sim(&config, scenario("full-body-stress"), SkinMode::Event, 3);
    let mut dec = skind_tools::skinsim::zoh::ZohDecoder::new();
    let mut ever_active = BTreeSet::new();
    run(&mut s, 1.0, |_, out| {
        for (_, f) in out.iter() {
            dec.feed(f);
        }
        for (id, sample) in &dec.cells {
            if f_z(&config, sample) > 0.0 {
                ever_active.insert(*id);
            }
        }
    });
    assert_eq!(ever_active.len(), 253, "every cell active at some point in the first second");
    assert_eq!(dec.events_per_cell.len(), 253, "every cell sends events");
    assert!(dec.events_per_cell.values().all(|&n| n >= 20), "and keeps changing");
}

#[test]
fn every_shipped_scenario_parses() {
    for name in ["idle", "paper-push", "multi-contact", "full-body-stress"] {
        let s = scenario(name);
        assert_eq!(s.name, name);
        assert!(s.duration_s > 0.0);
    }
}

/// `--start-on-command`: the scenario is held at its start (nothing touches the arm) until the
/// first COMMAND frame, then plays from there; `--repeat` plays it again after its duration.
#[test]
fn the_scenario_clock_starts_at_the_first_command_and_repeats() {
    use skind_tools::skinsim::{Outbox, ScenarioClock, SimOptions, SkinSim};
    let config = tomm();
    let sc = scenario("paper-push");
    let duration_ns = (sc.duration_s * 1e9) as u64;
    let clock = ScenarioClock { on_first_command: true, repeat: true };
    let options = SimOptions { seed: 3, mode: Some(SkinMode::Data), scenario_clock: clock, ..Default::default() };
    let mut s = SkinSim::new(&config, sc.clone(), options).expect("sim");
    // Phase III (active cells: the push) lies 4.1..6.4 s into the scenario.
    let push = sc.phases.iter().find(|p| p.name == "III").expect("phase III").clone();
    assert!(push.start <= 5.5 && push.end > 5.5, "{push:?}");
    assert_eq!((s.scenario_ns(0), s.scenario_ns(30_000_000_000)), (0, 0), "held before any command");
    let mut frame = [0u8; 64];
    let header = skin_protocol::FrameHeader {
        flags: skin_protocol::Flags::COMMAND,
        box_id: 1,
        sequence: 1,
        ..Default::default()
    };
    let n = skin_protocol::emit_frame(
        &header,
        &[skin_protocol::Record::Command(skin_protocol::Command::RequestKeyframe { cell: skin_protocol::ALL_CELLS })],
        &mut frame,
    )
    .unwrap();
    let t_cmd = 40_000_000_000;
    s.handle_command_on(t_cmd, &frame[..n], None, &mut Outbox::new()).unwrap();
    assert_eq!(s.scenario_ns(t_cmd + 3_000_000_000), 3_000_000_000);
    assert_eq!(s.scenario_ns(t_cmd + duration_ns + 3_000_000_000), 3_000_000_000, "played again");
    // The held scenario touches no cell; 5.5 s after the command the push does.
    let active = |s: &mut SkinSim, t: u64| {
        let mut out = Outbox::new();
        s.step_scripted(t, &mut out);
        out.iter()
            .flat_map(|(_, f)| skin_protocol::decode(f).unwrap().1.collect::<Vec<_>>())
            .filter(|r| matches!(r, Record::Data(d) if f_z(&config, d) > 0.0))
            .count()
    };
    let mut before = 0;
    for k in 0..50 {
        before += active(&mut s, 30_000_000_000 + k * 4_000_000);
    }
    assert_eq!(before, 0, "nothing touches the arm before the first command");
    let mut during = 0;
    for k in 0..50 {
        during += active(&mut s, t_cmd + 5_500_000_000 + k * 4_000_000);
    }
    assert!(during > 0, "the push 5.5 s after the command touches cells");
}
