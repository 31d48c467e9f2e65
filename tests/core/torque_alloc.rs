//! A tick of either controller allocates nothing: the counting global allocator around the
//! per-tick calls (Alg. 3 + 4, Alg. 5 + 6, both algorithms, moving and still robot).

use skind::control::torque::{Algorithm, CellEvent, DataController, EventController};
use skind::model::RobotModel;
use skind::skin::{Calibration, CellIndex, RawSample};

use crate::support::alloc_guard;
use crate::support::torque::*;

/// Allocations and reallocations on this thread so far (the binary's counting allocator).
fn allocations() -> u64 {
    alloc_guard::thread_counts().acquisitions()
}

#[test]
fn ticks_allocate_nothing() {
    let mut rng = Rng(42);
    let robot = RobotModel::ur5();
    let cells = random_cells(&mut rng, 200);
    let th = skind::skin::Thresholds { f_c_th: 0.01, f_p_th: 0.05, f_z_th: 0.2, f_z_e_th: 0.05, q_e_th: 1e-4 };
    let g = gains();
    let index = CellIndex::new(&cells).unwrap();
    let calibration = Calibration::new(&cells);
    // Stimuli prepared before counting.
    let raw: Vec<(u16, RawSample)> = (0..6_000)
        .map(|_| {
            let id = 1 + rng.below(cells.len() + 5) as u16; // a few unknown ids
            let force = [rng.below(1024) as u16, rng.below(1024) as u16, rng.below(1024) as u16];
            (id, RawSample { force, proximity: rng.below(65536) as u16 })
        })
        .collect();
    let qs: Vec<[f64; 6]> = (0..120).map(|t| if t % 3 == 0 { [0.2; 6] } else { rng.q() }).collect();

    for alg in [Algorithm::ComponentWise, Algorithm::CellWise] {
        let mut data = DataController::new(&robot, &cells, &th, &g, alg);
        let mut event = EventController::new(&robot, &cells, &th, &g, alg);
        let before = allocations();
        let mut sink = 0.0;
        for (t, q) in qs.iter().enumerate() {
            for (id, sample) in &raw[t * 50..(t + 1) * 50] {
                let Some(i) = index.get(*id) else { continue };
                let Some((fc, fp)) = calibration.normalise(i, sample) else { continue };
                data.on_sample(i, fc, fp); // Alg. 3
                event.on_event(i, CellEvent::Force(fc)); // Alg. 5
                event.on_event(i, CellEvent::Proximity(fp));
            }
            sink += data.update(q)[0] + event.update(q)[1]; // Alg. 4, Alg. 6
            sink += (data.stats().active_cells + event.stats().active_joints) as f64;
        }
        let during = allocations() - before;
        assert!(sink.is_finite());
        assert!(data.stats().active_cells > 0 && event.stats().joint_events > 30);
        assert_eq!(during, 0, "{alg:?}: {during} allocations during ticks");
    }
    // The counter works: an allocation is seen.
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 16]);
    assert!(allocations() > before && v.len() == 16);
}
