//! `skinctl tune` against the real daemon (in-process, control socket on) with skin-sim on an
//! idle skin where two cells misbehave (one stuck at full scale, as `skin-sim --stuck` makes it;
//! one frozen, with no noise): the proposed thresholds lie above the noise of every healthy cell,
//! and exactly the two faulty cells are flagged broken.

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use skind::calibration::{FORCE_FULL_SCALE, PROXIMITY_FULL_SCALE, Proposal};
use skind::daemon::{Daemon, Options};
use skind::skin::SkinMode;
use skind_tools::sim::demo::{SkinThread, loopback_config};
use skind_tools::sim::skinsim::{CellFault, FaultKind, Scenario, SimOptions};
use skind_tools::sim::ursim::{Flavour, SimConfig, UrSim};

fn root(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(p)
}

#[test]
fn tune_proposes_thresholds_above_the_noise_and_flags_the_stuck_cells() {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    let config = skind::config::load(root("config/tomm-right-arm.toml")).unwrap();
    let scenario = Scenario::load(root("config/scenarios/idle.toml")).unwrap();
    let ids: Vec<u16> = config.skin().cells.iter().map(|c| c.id).collect();
    let (stuck, frozen) = (ids[10], ids[ids.len() / 2]);

    let ursim = rt.block_on(UrSim::start(SimConfig::loopback(Flavour::ESeries))).unwrap();
    let dir = std::env::temp_dir().join(format!("skind-tune-daemon-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let socket = dir.join("skind.sock");
    let mut cfg = loopback_config(&config, &ursim).unwrap();
    cfg = cfg
        .with_edits(|f| {
            f.runtime.control_socket = Some(socket.to_string_lossy().into_owned());
        })
        .expect("a valid edit");
    let opts = Options { mode: Some(SkinMode::Data), control_socket: true, ..Options::default() };
    let daemon = rt.block_on(async { Daemon::start(&cfg, &opts).await }).unwrap();
    let cfg = cfg
        .with_edits(|f| {
            for (b, a) in f.skin.boxes.iter_mut().zip(&daemon.listen) {
                b.listen = Some(a.unwrap().to_string());
            }
        })
        .expect("a valid edit");
    let faults = vec![
        CellFault { cell: stuck, kind: FaultKind::StuckMax, start: 0.0 },
        CellFault { cell: frozen, kind: FaultKind::Frozen, start: 0.0 },
    ];
    let sim_opts = SimOptions { mode: Some(SkinMode::Data), cell_faults: faults, ..SimOptions::default() };
    let skin = SkinThread::start(&cfg, scenario, sim_opts, Some(ursim.rtde_addr()), None).unwrap();
    // Samples flow before the collection starts.
    let t0 = std::time::Instant::now();
    while daemon.shared.boxes[0].counters.snapshot(0).records == 0 {
        assert!(t0.elapsed() < Duration::from_secs(10), "no skin records reached the daemon");
        std::thread::sleep(Duration::from_millis(20));
    }

    let out = Command::new(env!("CARGO_BIN_EXE_skinctl"))
        .args(["tune", "--seconds", "2", "--json", "--no-plot", "--socket"])
        .arg(&socket)
        .output()
        .unwrap();
    skin.finish();
    rt.block_on(daemon.stop(Duration::from_secs(2)));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "skinctl tune failed: {stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(v["ok"], true);
    assert_eq!(v["applied"], false, "tune applies only with --apply");
    let p: Proposal = serde_json::from_value(v["proposal"].clone()).unwrap();
    let (f_c_th, f_p_th) = (p.f_c_th.expect("an F_c,th proposal"), p.f_p_th.expect("an F_p,th proposal"));
    assert_eq!(p.cells.len(), ids.len(), "every cell reported");
    let mut broken = Vec::new();
    for c in &p.cells {
        if c.is_broken() {
            broken.push(c.id);
            continue;
        }
        assert!(c.samples > 100, "cell {}: {c:?}", c.id);
        assert!(f_c_th * FORCE_FULL_SCALE > c.force_noise, "cell {}: F_c,th {f_c_th} not above its noise", c.id);
        assert!(f_p_th * PROXIMITY_FULL_SCALE > c.proximity_noise, "cell {}: F_p,th {f_p_th} not above", c.id);
    }
    broken.sort_unstable();
    let mut want = vec![stuck, frozen];
    want.sort_unstable();
    assert_eq!(broken, want, "flagged cells");
    // The stuck cell does not drag the thresholds up: they stay small (normalised units).
    assert!(f_c_th < 0.05 && f_p_th < 0.05, "F_c,th {f_c_th}, F_p,th {f_p_th}");
    // Event thresholds above the idle noise's swing, below a light touch.
    let force = p.event_delta_force.expect("an event_delta_force proposal");
    assert!(force >= 1 && f64::from(force) < f_c_th * FORCE_FULL_SCALE, "force {force}, F_c,th {f_c_th}");
    assert!(p.event_delta_proximity.is_some_and(|d| d >= 1));
    std::fs::remove_dir_all(&dir).ok();
}
