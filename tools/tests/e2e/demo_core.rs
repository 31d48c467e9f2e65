//! The demo's core (`skind_tools::sim::demo::run_demo`) on the first 6.4 s of paper-push (phases I-III:
//! idle, approach, push) in data and event mode: the summary's numbers make sense and the plot is
//! a valid PNG.

use std::path::PathBuf;

use skind::skin::SkinMode;
use skind_tools::sim::demo::{DemoOptions, png_size, run_demo, summary_text};
use skind_tools::sim::skinsim::Scenario;

fn root(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(p)
}

#[test]
fn paper_push_phases_one_to_three_in_both_modes() {
    // Whole: the push must reach the daemon within the 6.4 s of real time it plays, with
    // skin-sim following ur-sim's arm live; other tests' daemons on the same core can delay it
    // past the window.
    let _turn = crate::support::whole_machine();
    let config = skind::config::load(root("config/tomm-right-arm.toml")).unwrap();
    let scenario = Scenario::load(root("config/scenarios/paper-push.toml")).unwrap();
    let out = std::env::temp_dir().join(format!("skind-demo-test-{}.png", std::process::id()));
    let opts = DemoOptions {
        config,
        scenario,
        modes: vec![SkinMode::Data, SkinMode::Event],
        duration_s: Some(6.4),
        out: Some(out.clone()),
    };
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let mut lines = 0;
    let demo = rt.block_on(run_demo(&opts, &mut |_| lines += 1)).unwrap();
    let text = summary_text(&demo);
    println!("{text}");
    assert!(lines > 20, "the live status was updated {lines} times");
    assert_eq!(demo.runs.len(), 2);
    for r in &demo.runs {
        let m = r.mode;
        assert!((r.scenario_s - 6.4).abs() < 1e-9);
        assert!(r.states_seen.iter().any(|s| s == "active"), "{m:?}: {:?}", r.states_seen);
        // Phases I, II, III seen; only III has active cells (paper-push's Table I).
        let names: Vec<&str> = r.phases.iter().filter(|p| p.ticks > 0).map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["I", "II", "III"], "{m:?}");
        assert_eq!(r.phases[0].max_active_cells, 0, "{m:?}");
        assert_eq!(r.phases[1].max_active_cells, 0, "{m:?}");
        assert!(r.phases[2].max_active_cells >= 2, "{m:?}: {:?}", r.phases[2]);
        assert_eq!(r.phases[0].peak_qd, 0.0, "{m:?}: the arm must not move before the touch");
        // The push produced torque and the arm moved away from the object.
        assert!(r.peak_fz > 1.0 && r.peak_fz < 50.0, "{m:?}: peak F_z {}", r.peak_fz);
        assert!(r.peak_tau > 0.5, "{m:?}: peak tau {}", r.peak_tau);
        assert!(r.peak_qd > 0.05, "{m:?}: peak |qd| {}", r.peak_qd);
        assert!(r.moved_away_m > 0.01, "{m:?}: moved {} m along the push", r.moved_away_m);
        assert!(r.moved_away_m <= r.cell_displacement_m + 1e-9);
        // Nothing lost between skin-sim and the daemon.
        let c = &r.counters;
        assert_eq!(c.frames, r.sim.frames_sent, "{m:?}");
        assert_eq!((c.queue_drops, c.sequence_gaps, c.malformed_frames, c.unknown_cells), (0, 0, 0, 0), "{m:?}");
        assert!(c.records > 0);
        // 6.4 s at 500 Hz is 3200 ticks; event mode rests (a tick per rest_period_ms) while
        // nothing touches the skin, and runs at 500 Hz through the push (2.3 s of phase III).
        let min_ticks = if m == SkinMode::Data { 2000 } else { 500 };
        assert!(r.ticks > min_ticks && r.lateness.count > 0, "{m:?}: {} ticks", r.ticks);
        assert!(r.lateness.p50_ns <= r.lateness.p99_ns && r.lateness.p99_ns <= r.lateness.max_ns);
        assert!(r.cpu_process_pct > 0.0 && r.cpu_control_pct > 0.0, "{m:?}");
        assert!(r.stopped_cleanly, "{m:?}");
    }
    // Event mode sends far fewer frames. (The same response in both modes within a tolerance, the
    // paper's Fig. 7 claim, is the end-to-end tests' job: on a loaded machine a fault during the
    // push changes the response, which this test does not try to exclude.)
    let (d, e) = (&demo.runs[0], &demo.runs[1]);
    assert!(e.counters.frames * 2 < d.counters.frames, "{} vs {}", e.counters.frames, d.counters.frames);
    assert!(e.ticks < d.ticks, "event mode rests while nothing touches: {} vs {} ticks", e.ticks, d.ticks);
    assert_eq!(png_size(&out).unwrap(), (1600, 1140));
    assert!(text.contains("plot (Fig. 7)"));
    std::fs::remove_file(&out).ok();
}
