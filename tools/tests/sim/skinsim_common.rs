//! Helpers shared by the skinsim_* tests.
#![allow(dead_code)]

use std::path::PathBuf;

use skin_protocol::CellSample;
use skind::config::Config;
use skind::skin::SkinMode;
use skind_tools::skinsim::{Outbox, Scenario, SimOptions, SkinSim};

pub fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

pub fn tomm() -> Config {
    skind::config::load(repo("config/tomm-right-arm.toml")).expect("TOMM config")
}

pub fn minimal() -> Config {
    skind::config::load(repo("config/minimal.toml")).expect("minimal config")
}

pub fn scenario(name: &str) -> Scenario {
    Scenario::load(repo(&format!("config/scenarios/{name}.toml"))).expect("scenario")
}

pub fn sim(config: &Config, scenario: Scenario, mode: SkinMode, seed: u64) -> SkinSim {
    SkinSim::new(config, scenario, SimOptions { seed, mode: Some(mode), ..Default::default() }).expect("sim")
}

/// A simulation whose cells sample at `rate_hz` (tests that sweep whole scenarios use 50 Hz: the
/// physics is the same, the debug build five times faster).
pub fn sim_at(config: &Config, scenario: Scenario, mode: SkinMode, seed: u64, rate_hz: f64) -> SkinSim {
    SkinSim::new(
        config,
        scenario,
        SimOptions { seed, mode: Some(mode), sample_rate_hz: Some(rate_hz), ..Default::default() },
    )
    .expect("sim")
}

/// Run `sim` on its scenario's q from 0 to `until_s` in steps of its tick, handing every step's
/// frames to `each(t_ns, frames)`.
pub fn run(sim: &mut SkinSim, until_s: f64, mut each: impl FnMut(u64, &Outbox)) {
    let mut out = Outbox::new();
    let tick = sim.tick_ns();
    let steps = (until_s * 1e9 / tick as f64).round() as u64;
    for k in 0..=steps {
        out.clear();
        let t = k * tick;
        sim.step_scripted(t, &mut out);
        each(t, &out);
    }
}

/// F_z of Alg. 1 of the first paper for one raw sample with the config's calibration.
pub fn f_z(config: &Config, s: &CellSample) -> f64 {
    let Some(cell) = config.skin().cells.iter().find(|c| c.id == s.cell) else { return 0.0 };
    let th = &config.thresholds();
    let g = &config.gains();
    let mut f_c = 0.0;
    for j in 0..3 {
        f_c += (f64::from(s.force[j]) / 1024.0 - cell.baseline[j]) * cell.scale[j];
    }
    let mut f_p = (f64::from(s.proximity) / 65536.0 - cell.baseline[3]) * cell.scale[3];
    if f_c < th.f_c_th {
        f_c = 0.0;
    }
    if f_p < th.f_p_th {
        f_p = 0.0;
    }
    let f_z = g.alpha_c * f_c + g.alpha_p * f_p;
    if f_z < th.f_z_th { 0.0 } else { f_z }
}
