//! `skind --record FILE` over real sockets: ur-sim and skin-sim's paper-push (into phase III)
//! against the daemon in data mode, recording. Every tick is a row, the file agrees with the
//! status and with the arm, and the pressed cell is named by its id.

use std::collections::HashSet;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use skind::control_socket::ControlHandler;
use skind::daemon::{Daemon, Options, RecordOptions};
use skind::skin::SkinMode;
use skind_tools::sim::skinsim::runner::{RunOptions, run_realtime};
use skind_tools::sim::skinsim::transport::Transport;
use skind_tools::sim::skinsim::{Scenario, SimOptions, SkinSim};

use crate::support::daemon::example_arm_on_ursim;

#[test]
fn a_recording_has_a_row_per_tick_with_the_arm_state_and_the_pressed_cell() {
    // Whole: every tick must be a row and the push must reach the command in 5.2 s of real
    // time, which other tests' daemons on the same core can delay past the contact.
    let _turn = crate::support::whole_machine();
    let path = std::env::temp_dir().join(format!("skind-e2e-record-{}.csv", std::process::id()));
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let (config, summary, status) = rt.block_on(async {
        let (ur, config) = example_arm_on_ursim(|c| {
            // Generous time-outs: a loaded machine's debug build, and this is about the file.
            *c = c
                .with_edits(|f| {
                    f.runtime.skin_silence_ms = 1000;
                    f.rtde.stale_after_ms = 500;
                })
                .expect("a valid edit");
        })
        .await;
        let record = Some(RecordOptions { path: path.clone(), interval: Duration::ZERO });
        let opts = Options { mode: Some(SkinMode::Data), record, ..Options::default() };
        let daemon = Daemon::start(&config, &opts).await.expect("daemon");
        let to = daemon.listen[0].expect("UDP box");
        let cfg = config.clone();
        tokio::task::spawn_blocking(move || {
            let mut t = Transport::udp(&cfg.skin().boxes, Some(to)).expect("skin-sim sockets");
            let scenario =
                Scenario::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/scenarios/paper-push.toml")).unwrap();
            let mut sim = SkinSim::new(&cfg, scenario, SimOptions::default()).expect("skin-sim");
            // Through the first second of contact (phase III starts at 4.1 s).
            let ro = RunOptions { duration: Some(Duration::from_millis(5200)), ..RunOptions::default() };
            run_realtime(&mut sim, &mut t, &ro, &AtomicBool::new(false));
        })
        .await
        .unwrap();
        let status = daemon.handler.status();
        let summary = daemon.stop(Duration::from_secs(3)).await;
        drop(ur);
        (config, summary, status)
    });
    let text = std::fs::read_to_string(&path).expect("the recording");
    let _ = std::fs::remove_file(&path);

    let running = status.recording.expect("the status shows the recording");
    assert_eq!(running.path, path.display().to_string());
    assert_eq!((running.dropped, running.unwritten, running.error), (0, 0, None));

    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(rows.iter().all(|r| r.len() == header.len()), "every row has every column");
    // Every tick of the run is a row: data mode never rests, and nothing was dropped.
    assert_eq!(rows.len() as u64, summary.loop_stats.ticks, "rows against ticks");
    assert!(rows.len() as u64 > running.rows, "the file kept growing after the status was taken");

    let t: Vec<f64> = rows.iter().map(|r| r[col("t_s")].parse().unwrap()).collect();
    assert!(t.windows(2).all(|w| w[1] > w[0]), "time increases");
    let mut steps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    steps.sort_by(f64::total_cmp);
    assert!((steps[steps.len() / 2] - 0.002).abs() < 2e-4, "median step {} s", steps[steps.len() / 2]);

    let states: HashSet<&str> = rows.iter().map(|r| r[col("state")]).collect();
    assert!(states.contains("active"), "{states:?}");
    assert!(rows.iter().all(|r| r[col("mode")] == "data"));
    // Once the robot state flows, q is ur-sim's arm: still at its initial pose before contact.
    let first_q = rows.iter().find(|r| !r[col("q1")].is_empty()).expect("a row with robot state");
    let q: Vec<f64> = (1..=6).map(|j| first_q[col(&format!("q{j}"))].parse().unwrap()).collect();
    let initial = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0];
    assert!(q.iter().zip(initial).all(|(a, b)| (a - b).abs() < 1e-3), "{q:?}");

    // Contact: rows with active cells name a configured cell, and the arm is commanded to move.
    let ids: HashSet<String> = config.skin().cells.iter().map(|c| c.id.to_string()).collect();
    let touched: Vec<&Vec<&str>> = rows.iter().filter(|r| r[col("active_cells")] != "0").collect();
    assert!(touched.len() > 100, "{} rows in contact", touched.len());
    assert!(touched.iter().all(|r| ids.contains(r[col("fz_cell")])), "pressed cells are configured ids");
    let moving = touched.iter().any(|r| {
        (1..=6).any(|j| r[col(&format!("qd_cmd{j}"))].parse::<f64>().unwrap().abs() > 1e-3)
            && (1..=6).any(|j| r[col(&format!("tau_skin{j}"))].parse::<f64>().unwrap().abs() > 1e-3)
    });
    assert!(moving, "the skin torque and the command show the reaction");
}
