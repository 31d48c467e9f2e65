//! Event mode (Alg. 5-6) against data mode (Alg. 3-4) for the same stimulus sequence, and the
//! edge cases of Alg. 1.

use skind::control::torque::{Algorithm, CellEvent, DataController, EventController};
use skind::model::{DOF, RobotModel};
use skind::skin::Fusion;
use skind::skin::{Cell, Gains, Thresholds};

use crate::support::torque::*;

/// One step of a stimulus: new (F_c, F_p) of some cells, and the joint position.
struct Step {
    changes: Vec<(usize, f64, f64)>,
    q: [f64; DOF],
}

fn stimulus(rng: &mut Rng, n: usize, steps: usize, moving: bool) -> Vec<Step> {
    let mut q = rng.q();
    let mut state = vec![(0.0, 0.0); n];
    (0..steps)
        .map(|_| {
            let mut changes = Vec::new();
            for _ in 0..rng.below(n.min(8) + 1) {
                let i = rng.below(n);
                let (mut fc, mut fp) = state[i];
                match rng.below(4) {
                    0 => fc = 0.0,
                    1 => fp = rng.range(0.0, 0.5),
                    2 => fc = rng.range(0.0, 0.6),
                    _ => (fc, fp) = (rng.range(0.0, 0.6), 0.0),
                }
                state[i] = (fc, fp);
                changes.push((i, fc, fp));
            }
            if moving && rng.f64() < 0.7 {
                for v in &mut q {
                    *v += rng.range(-2e-3, 2e-3);
                }
            }
            Step { changes, q }
        })
        .collect()
}

/// Runs both controllers; calls `check` after each step with (data, event, data tau, event tau).
fn run(
    robot: &RobotModel,
    cells: &[Cell],
    th: &Thresholds,
    steps: &[Step],
    mut check: impl FnMut(&DataController, &EventController, &[f64; DOF], &[f64; DOF]),
) {
    let g = gains();
    let mut data = DataController::new(robot, cells, th, &g, Algorithm::ComponentWise);
    let mut event = EventController::new(robot, cells, th, &g, Algorithm::ComponentWise);
    let mut last = vec![(0.0, 0.0); cells.len()];
    let mut current = vec![(0.0, 0.0); cells.len()];
    for step in steps {
        for &(i, fc, fp) in &step.changes {
            current[i] = (fc, fp);
        }
        // Data mode: every cell reports every period.
        for (i, &(fc, fp)) in current.iter().enumerate() {
            data.on_sample(i, fc, fp);
        }
        // Event mode: only changed channels arrive, as events.
        for (i, (&(fc, fp), prev)) in current.iter().zip(last.iter_mut()).enumerate() {
            if fc != prev.0 {
                event.on_event(i, CellEvent::Force(fc));
            }
            if fp != prev.1 {
                event.on_event(i, CellEvent::Proximity(fp));
            }
            *prev = (fc, fp);
        }
        let td = data.update(&step.q);
        let te = event.update(&step.q);
        check(&data, &event, &td, &te);
    }
}

#[test]
fn event_mode_equals_data_mode_with_zero_event_thresholds() {
    for seed in 0..20u64 {
        let mut rng = Rng(seed);
        let robot = RobotModel::ur5();
        let cells = random_cells(&mut rng, 60);
        let th = Thresholds { f_c_th: 0.01, f_p_th: 0.05, f_z_th: 0.2, f_z_e_th: 0.0, q_e_th: 0.0 };
        let steps = stimulus(&mut rng, cells.len(), 300, seed % 2 == 0);
        let mut seen = 1e-9_f64;
        let mut nonzero = 0;
        run(&robot, &cells, &th, &steps, |d, e, td, te| {
            seen = seen.max(max_abs(td));
            nonzero += usize::from(max_abs(td) > 0.0);
            assert_eq!(d.fz_all(), e.fz_all());
            assert!(max_diff(td, te) <= 1e-12 * seen, "seed {seed}: {td:?} vs {te:?}");
            assert_eq!((d.stats().active_cells, d.stats().k_max), (e.stats().active_cells, e.stats().k_max));
        });
        assert!(nonzero > 100, "the stimulus must produce torque");
    }
}

/// R_i: a bound on |^it_0 - ^mt_0| for every frame m <= k of the cell's chain (chain length).
fn reach(robot: &RobotModel, cell: &Cell) -> f64 {
    let chain: f64 = robot.dh[..cell.link].iter().map(|j| j.a.abs() + j.d.abs()).sum();
    chain + cell.translation().norm()
}

#[test]
fn event_mode_stays_within_the_documented_bound_of_data_mode() {
    for seed in 100..120u64 {
        let mut rng = Rng(seed);
        let robot = RobotModel::ur5();
        let cells = random_cells(&mut rng, 60);
        let th = Thresholds { f_c_th: 0.01, f_p_th: 0.05, f_z_th: 0.2, f_z_e_th: 1.5, q_e_th: 3e-3 };
        let reaches: Vec<f64> = cells.iter().map(|c| reach(&robot, c)).collect();
        let steps = stimulus(&mut rng, cells.len(), 300, true);
        let (mut worst, mut differed, mut skipped_joint_events) = (0.0_f64, 0, 0);
        let mut last_joint_events = 0;
        run(&robot, &cells, &th, &steps, |d, e, td, te| {
            // Per cell: |F_z^e - F_z^d| < F_z,e,th (the invariant of Alg. 5 l. 13).
            let mut bound = 0.0;
            for (i, (&fd, &fe)) in d.fz_all().iter().zip(e.fz_all()).enumerate() {
                assert!((fd - fe).abs() < th.f_z_e_th, "cell {i}: {fd} vs {fe}");
                // docs/skin-torque.md: R_i (|F^e - F^d| + 2 DOF q_e,th F^d).
                bound += reaches[i] * ((fe - fd).abs() + 2.0 * DOF as f64 * th.q_e_th * fd);
            }
            let diff = max_diff(td, te);
            assert!(diff <= bound * (1.0 + 1e-9) + 1e-12, "seed {seed}: diff {diff} > bound {bound}");
            worst = worst.max(diff / bound.max(1e-300));
            differed += usize::from(diff > 1e-9);
            skipped_joint_events += usize::from(e.stats().joint_events == last_joint_events);
            last_joint_events = e.stats().joint_events;
        });
        assert!(differed > 0 && skipped_joint_events > 0, "the thresholds must matter in this test");
        assert!(worst <= 1.0);
    }
}

fn fusion(f_c_th: f64, f_p_th: f64, f_z_th: f64, alpha_c: f64, alpha_p: f64) -> Fusion {
    Fusion::new(&Thresholds { f_c_th, f_p_th, f_z_th, f_z_e_th: 0.0, q_e_th: 0.0 }, &Gains { alpha_c, alpha_p })
}

#[test]
fn algorithm_1_edge_cases() {
    let f = fusion(0.015, 0.05, 0.2, 40.0, 5.0);
    // F_c exactly at F_c,th is kept (l. 1 zeroes only F_c < F_c,th); just below is zeroed.
    assert_eq!(f.fz(0.015, 0.0), 40.0 * 0.015);
    assert_eq!(f.fz(0.015 - 1e-12, 0.0), 0.0);
    // F_p likewise.
    assert_eq!(f.fz(0.0, 0.05), 5.0 * 0.05);
    assert_eq!(f.fz(0.0, 0.05 - 1e-12), 0.0);
    // Both parts add (l. 7).
    assert_eq!(f.fz(0.1, 0.1), 40.0 * 0.1 + 5.0 * 0.1);
    // F_z exactly at F_z,th is kept (l. 8 zeroes only F_z < F_z,th), below is zeroed.
    let g = fusion(0.0, 0.0, 2.0, 40.0, 5.0);
    assert_eq!(g.fz(0.05, 0.0), 2.0);
    assert_eq!(g.fz(0.0499, 0.0), 0.0);
    // Zero gains: nothing is ever active, whatever the input.
    let z = fusion(0.0, 0.0, 0.0, 0.0, 0.0);
    assert_eq!(z.fz(1.0, 1.0), 0.0);
    // One zero gain: only the other modality counts.
    let p = fusion(0.0, 0.0, 0.0, 0.0, 5.0);
    assert_eq!((p.fz(1.0, 0.0), p.fz(1.0, 0.2)), (0.0, 1.0));
    // All thresholds 0: F_z = 0 (inactive) only for zero input.
    assert_eq!(z.fz(0.0, 0.0), 0.0);
    assert!(fusion(0.0, 0.0, 0.0, 1.0, 1.0).fz(1e-300, 0.0) > 0.0);
    // Negative or non-finite inputs never produce force.
    assert_eq!(f.fz(-1.0, -1.0), 0.0);
    assert_eq!(f.fz(f64::NAN, 0.1), 5.0 * 0.1);
    assert_eq!(f.fz(f64::INFINITY, 0.0), 0.0);
}

#[test]
fn event_threshold_and_joint_threshold_follow_alg_5_and_6() {
    let robot = RobotModel::ur5();
    let cells = random_cells(&mut Rng(7), 3);
    let th = Thresholds { f_c_th: 0.0, f_p_th: 0.0, f_z_th: 0.0, f_z_e_th: 1.0, q_e_th: 0.01 };
    let g = Gains { alpha_c: 10.0, alpha_p: 0.0 };
    let mut e = EventController::new(&robot, &cells, &th, &g, Algorithm::ComponentWise);
    let q0 = [0.1, -1.0, 1.2, 0.3, -0.4, 0.5];
    e.update(&q0);
    assert_eq!(e.stats().joint_events, 1); // the first update is always a joint event
    assert!(e.on_event(0, CellEvent::Force(0.5)));
    // Between two non-zero values a change of exactly F_z,e,th applies (l. 13 ignores only
    // < F_z,e,th); smaller is ignored.
    assert!(!e.on_event(0, CellEvent::Force(0.599)));
    assert!(e.on_event(0, CellEvent::Force(0.6)));
    assert_eq!(e.fz(0), Some(6.0));
    assert!(!e.on_event(0, CellEvent::Force(0.65)));
    assert!(!e.on_event(9, CellEvent::Force(1.0))); // out of range: rejected, no panic
    let s = e.stats();
    assert_eq!((s.events_applied, s.events_ignored, s.rejected, s.active_cells), (2, 2, 1, 1));
    let tau = e.tau();
    assert!(max_abs(&tau) > 0.0);
    // A joint change of exactly q_e,th is no joint event (l. 3 needs > q_e,th).
    let mut q = q0;
    q[2] += 0.01 * (1.0 - 1e-9);
    assert_eq!(e.update(&q), tau);
    assert_eq!(e.stats().joint_events, 1);
    q[2] = q0[2] + 0.011;
    let moved = e.update(&q);
    assert_eq!(e.stats().joint_events, 2);
    assert_ne!(moved, tau);
    // Non-finite q is rejected and counted.
    assert_eq!(e.update(&[f64::NAN; DOF]), moved);
    assert_eq!(e.stats().rejected, 2);
    // Releasing the only cell returns tau to exactly 0.
    assert!(e.on_event(0, CellEvent::Force(0.0)));
    assert_eq!(e.tau(), [0.0; DOF]);
    assert_eq!((e.stats().active_cells, e.stats().active_joints, e.stats().k_max), (0, 0, 0));
}

/// Alg. 5 l. 13 compares the new F_z with the stored one, also when the event turns the cell on
/// or off. With F_z,e,th = 0.5 N (every other value minimal.toml's) a hand hovers over cell 1
/// (proximity: F_z = alpha_p F_p = 1.2 N), backs off (0.3 N, a change of 0.9 N), then leaves (a
/// change of 0.3 N < F_z,e,th): the release must still be applied, or the cell stays active and
/// its torque stays in tau_skin for ever. Likewise a touch lighter than F_z,e,th is not lost.
#[test]
fn a_release_is_never_lost_to_the_event_threshold() {
    let mut cfg = skind::config::load("config/minimal.toml").unwrap();
    cfg = cfg
        .with_edits(|f| {
            f.thresholds.f_z_e_th = 0.5;
        })
        .expect("a valid edit");
    let q0 = [0.0, -1.2, 1.4, -1.8, -1.57, 0.0];
    let mut c =
        EventController::new(cfg.robot(), &cfg.skin().cells, &cfg.thresholds(), &cfg.gains(), Algorithm::ComponentWise);
    c.update(&q0);
    let alpha_p = cfg.gains().alpha_p;
    assert!(c.on_event(0, CellEvent::Proximity(1.2 / alpha_p)));
    assert!(c.on_event(0, CellEvent::Proximity(0.3 / alpha_p)));
    assert!(!c.on_event(0, CellEvent::Proximity(0.5 / alpha_p)), "0.2 N < F_z,e,th between two touches");
    assert!(c.on_event(0, CellEvent::Proximity(0.0)), "the release is applied");
    let tau = c.update(&q0);
    assert_eq!(c.stats().active_cells, 0, "the released cell is still active, F_z,0 = {:?}", c.fz(0));
    assert_eq!((c.fz(0), tau), (Some(0.0), [0.0; DOF]), "tau_skin of a released skin");
    // A light touch (0.3 N: above F_z,th = 0.2 N, below F_z,e,th) turns the cell on.
    assert!(c.on_event(0, CellEvent::Proximity(0.3 / alpha_p)));
    assert_eq!(c.stats().active_cells, 1);
    assert!(max_abs(&c.update(&q0)) > 0.0);
    assert!(c.on_event(0, CellEvent::Proximity(0.0)));
    assert_eq!((c.stats().active_cells, c.update(&q0)), (0, [0.0; DOF]));
    let s = c.stats();
    assert_eq!((s.events_applied, s.events_ignored), (5, 1));
}
