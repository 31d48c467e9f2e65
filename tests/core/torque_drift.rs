//! The incremental tau of the event-mode controller (Alg. 5 l. 30-36) does not drift: after
//! 10^7 random events on a still robot (no joint event re-sums it) tau equals a fresh sum over
//! the active cells within 1e-9 of the largest |tau| seen.
//!
//! The full 10^7 events run in an optimised build:
//! `cargo test --release -p skind --test core torque_drift -- --nocapture`. An unoptimised debug
//! build runs 5 x 10^5 (same code path, one twentieth of the events, to keep `cargo test` quick).

use skind::control::torque::{
    Algorithm, CellEvent, CellTerms, DataController, EventController, JointTerms, cell_torque_componentwise,
};
use skind::model::{DOF, RobotModel};
use skind::skin::Thresholds;

use crate::support::torque::*;

#[cfg(not(debug_assertions))]
const EVENTS: usize = 10_000_000;
#[cfg(debug_assertions)]
const EVENTS: usize = 500_000;

#[test]
fn ten_million_events_do_not_drift() {
    let mut rng = Rng(0x5EED);
    let robot = RobotModel::ur5();
    let cells = random_cells(&mut rng, 253);
    let th = Thresholds { f_c_th: 0.0, f_p_th: 0.0, f_z_th: 0.0, f_z_e_th: 0.0, q_e_th: 0.0 };
    let g = gains();
    let q = [0.3, -1.1, 1.4, -0.2, 0.9, 0.1];
    let mut event = EventController::new(&robot, &cells, &th, &g, Algorithm::ComponentWise);
    event.update(&q);

    // A plain running sum of the same increments, to show what the compensation removes.
    let mut joints = JointTerms::default();
    joints.update_all(event.frames());
    let terms: Vec<CellTerms> = cells.iter().map(CellTerms::new).collect();
    let mut naive = [0.0; DOF];
    let mut tau_i = vec![[0.0; DOF]; cells.len()];

    let mut seen = 0.0_f64;
    for _ in 0..EVENTS {
        let i = rng.below(cells.len());
        // Wide dynamic range: 1e-3 .. 1e3 normalised force, a quarter of the events release.
        let v = if rng.below(4) == 0 { 0.0 } else { 10f64.powf(rng.range(-3.0, 3.0)) };
        event.on_event(i, CellEvent::Force(v));
        let new = if v > 0.0 { cell_torque_componentwise(&joints, &terms[i], g.alpha_c * v) } else { [0.0; DOF] };
        for l in 0..DOF {
            naive[l] += new[l] - tau_i[i][l];
        }
        tau_i[i] = new;
        seen = seen.max(max_abs(&event.tau()));
    }
    assert_eq!(event.stats().joint_events, 1, "no joint event may re-sum tau in this test");
    assert_eq!(event.stats().events_applied as usize + event.stats().events_ignored as usize, EVENTS);

    // Fresh sum over the active cells: a new data-mode controller with the same F_z,i.
    let mut data = DataController::new(&robot, &cells, &th, &g, Algorithm::ComponentWise);
    for (i, &fz) in event.fz_all().iter().enumerate() {
        data.set_fz(i, fz);
    }
    let fresh = data.update(&q);
    let err = max_diff(&event.tau(), &fresh) / seen;
    let naive_err = max_diff(&naive, &fresh) / seen;
    println!(
        "{EVENTS} events: max|tau| seen {seen:.3e}, compensated error {err:.3e}, plain running sum {naive_err:.3e}"
    );
    assert!(seen > 0.0 && event.stats().active_cells > 100);
    assert!(err <= 1e-9, "compensated tau drifted: {err:e}");
    assert!(max_diff(&event.tau(), &event.tau_resummed()) / seen <= 1e-9);
}
