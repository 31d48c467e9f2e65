//! The packet-replay harness on virtual time (src/replay/): determinism of the command stream,
//! the closed loop moving the arm away from paper-push's stimulus, and data mode vs event mode
//! (the first paper's Fig. 7 claim). docs/replay.md has the tolerances and why.

use skind::config::{Config, load};
use skind::replay::replay;
use skind::skin::SkinMode;
use skind_tools::sim::generate::{ClosedLoop, GenerateOptions, Generated};
use skind_tools::sim::skinsim::Scenario;

fn config() -> Config {
    load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tomm-right-arm.toml")).expect("example config")
}

fn scenario() -> Scenario {
    Scenario::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/scenarios/paper-push.toml")).expect("paper-push")
}

/// Paper-push up to the end of phase IV (the contact is over by then).
const SECONDS: f64 = 9.0;

fn closed(config: &Config, mode: SkinMode, watch: Option<u16>) -> Generated {
    let mut o = GenerateOptions::closed_loop(config.rtde(), mode, SECONDS);
    o.watch_cell = watch;
    ClosedLoop::run(&config.pipeline(), scenario(), &o).expect("generation")
}

fn open(config: &Config, mode: SkinMode) -> Generated {
    let mut o = GenerateOptions::closed_loop(config.rtde(), mode, SECONDS);
    o.arm = None;
    ClosedLoop::run(&config.pipeline(), scenario(), &o).expect("generation")
}

/// Displacement of the watched cell along its initial outward normal [m] (negative: moved
/// away from an object pressing on it) and the smallest such value over the run.
fn normal_displacement(g: &Generated, cell: u16) -> (f64, f64) {
    let first = g.cell_trace.first().expect("trace");
    let n = {
        let c = config();
        let i = c.skin().cells.iter().position(|c| c.id == cell).expect("cell");
        skind_tools::sim::generate::cell_pose(c.robot(), c.skin(), i, &g.q[0]).1
    };
    let last = g.cell_trace.last().expect("trace");
    let min = g.cell_trace.iter().map(|s| (s.position - first.position).dot(&n)).fold(f64::INFINITY, f64::min);
    ((last.position - first.position).dot(&n), min)
}

#[test]
fn replaying_a_recording_twice_gives_byte_identical_commands_and_the_closed_loop_ones() {
    let _turn = crate::support::shared_machine();
    let c = config();
    for mode in [SkinMode::Data, SkinMode::Event] {
        let g = closed(&c, mode, None);
        assert!(g.commands.moving_ticks() > 50, "{mode:?}: the push must move the arm");
        let ticks = g.commands.samples.len() as u64;
        let (a, ca) = replay(&c.pipeline(), mode, &g.recording, 0, ticks);
        let (b, cb) = replay(&c.pipeline(), mode, &g.recording, 0, ticks);
        assert_eq!(a.to_bytes(), b.to_bytes(), "{mode:?}: two replays differ");
        assert_eq!(ca, cb);
        // The open-loop replay of what the closed loop saw is the closed loop's command stream.
        assert_eq!(a.to_bytes(), g.commands.to_bytes(), "{mode:?}: replay differs from the closed loop");
        assert_eq!(ca.frames, g.frames_sent, "{mode:?}: every frame decoded");
        assert_eq!((ca.malformed_frames, ca.foreign_sources, ca.sequence_gaps), (0, 0, 0));
        // A changed input changes the stream (the comparison can fail).
        let mut other = g.recording.clone();
        other.items.retain(|i| !matches!(i, skind::replay::Timed::Skin { arrival_ns, .. } if *arrival_ns > 4_500_000_000 && *arrival_ns < 4_600_000_000));
        let (d, _) = replay(&c.pipeline(), mode, &other, 0, ticks);
        assert_ne!(a.to_bytes(), d.to_bytes(), "{mode:?}: dropping 100 ms of frames must show");
    }
}

#[test]
fn the_closed_loop_moves_the_touched_cell_away_and_both_modes_agree() {
    let _turn = crate::support::shared_machine();
    let c = config();
    let fixed = open(&c, SkinMode::Data);
    let (cell, fixed_peak) = fixed.peak_cell.expect("paper-push touches a cell");
    assert!(fixed_peak > 5.0, "fixed arm: peak force {fixed_peak} N (15 N expected)");
    let data = closed(&c, SkinMode::Data, Some(cell));
    let event = closed(&c, SkinMode::Event, Some(cell));
    for (name, g) in [("data", &data), ("event", &event)] {
        let peak = g.cell_trace.iter().map(|s| s.force_n).fold(0.0, f64::max);
        // Moving away: the pressed cell feels far less than on a fixed arm...
        assert!(peak < 0.5 * fixed_peak, "{name}: peak force {peak} N vs {fixed_peak} N on a fixed arm");
        // ...and moved against its outward normal, i.e. in the direction of the push.
        let (end, min) = normal_displacement(g, cell);
        assert!(min < -0.01 && end < -0.01, "{name}: displacement along the normal {end} m (min {min})");
    }
    // Fig. 7: the same joint-velocity response in both modes, within 5 % on the peak |qd| and
    // the cell's displacement, and the motion starting within 40 ms (docs/replay.md; measured:
    // 0.5 % and the same tick, on virtual time nothing but the encoding differs).
    let (pd, pe) = (data.commands.peak_qd(), event.commands.peak_qd());
    assert!(pd > 0.02, "data mode peak |qd| {pd}");
    assert!((pd - pe).abs() <= 0.05 * pd, "peak |qd| data {pd} vs event {pe}");
    let (dd, de) = (normal_displacement(&data, cell).0, normal_displacement(&event, cell).0);
    assert!((dd - de).abs() <= 0.05 * dd.abs(), "displacement data {dd} vs event {de}");
    let (td, te) = (data.commands.first_motion_ns().unwrap(), event.commands.first_motion_ns().unwrap());
    assert!(td.abs_diff(te) <= 40_000_000, "first motion data {td} ns vs event {te} ns");
    eprintln!(
        "fig7: peak |qd| data {pd:.4} event {pe:.4} rad/s; displacement data {dd:.4} event {de:.4} m; first motion {td} / {te} ns; fixed-arm peak {fixed_peak:.2} N"
    );
}
