//! A behaviour tick allocates nothing (counting global allocator), for every preset, including
//! the fault paths (non-finite input, preset switch, reset).

use skind::config::ControlSection;
use skind::control::behaviour::{Behaviour, Preset};
use skind::model::RobotModel;

use crate::support::alloc_guard;

/// Allocations and reallocations on this thread so far: the harness's own threads allocate too.
fn allocations() -> u64 {
    alloc_guard::thread_counts().acquisitions()
}

#[test]
fn ticks_do_not_allocate() {
    let robot = RobotModel::ur5();
    let mut section = ControlSection { behaviour: "joint-spline".into(), ..Default::default() };
    section.q_g = Some([0.5, -1.0, 1.2, -0.3, 0.6, 0.3]);
    let mut b = Behaviour::new(&robot, skind::config::behaviour_params(&section, &robot, 0.002));
    let q = [0.3, -1.2, 1.0, -0.5, 0.4, 0.1];
    let before = allocations();
    b.reset(&q, &[0.0; 6]);
    let mut t = 0.0;
    for preset in Preset::ALL {
        b.set_preset(preset);
        for k in 0..500 {
            t += 0.002;
            let tau = if k % 100 < 50 { [2.0, -1.0, 0.5, 0.0, 0.0, 0.0] } else { [0.0; 6] };
            let cmd = b.tick(t, 0.002, &q, &[0.0; 6], &tau);
            std::hint::black_box(cmd);
        }
        std::hint::black_box(b.tick(t, f64::NAN, &[f64::NAN; 6], &[0.0; 6], &[f64::INFINITY; 6]));
        b.reset(&q, &[0.0; 6]);
    }
    let after = allocations();
    // The counter does see this thread's allocations.
    std::hint::black_box(Box::new([0u8; 64]));
    let probe = allocations();
    assert_eq!(after - before, 0, "allocations during ticks");
    assert_eq!(probe - after, 1, "the counting allocator works");
}
