//! A behaviour tick allocates nothing (counting global allocator), for every preset, including
//! the fault paths (non-finite input, preset switch, reset).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use skind::config::ControlSection;
use skind::control::behaviour::{Behaviour, Preset};
use skind::model::RobotModel;

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Only this test thread's allocations count (the harness's own threads allocate too).
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn ticks_do_not_allocate() {
    let robot = RobotModel::ur5();
    let mut section = ControlSection { behaviour: "joint-spline".into(), ..Default::default() };
    section.q_g = Some([0.5, -1.0, 1.2, -0.3, 0.6, 0.3]);
    let mut b = Behaviour::new(&robot, skind::config::behaviour_params(&section, &robot, 0.002));
    let q = [0.3, -1.2, 1.0, -0.5, 0.4, 0.1];
    COUNTING.with(|c| c.set(true));
    let before = ALLOCATIONS.load(Ordering::SeqCst);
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
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    // The counter does see this thread's allocations.
    std::hint::black_box(Box::new([0u8; 64]));
    let probe = ALLOCATIONS.load(Ordering::SeqCst);
    COUNTING.with(|c| c.set(false));
    assert_eq!(after - before, 0, "allocations during ticks");
    assert_eq!(probe - after, 1, "the counting allocator works");
}
