//! The `[control]` section: defaults, preset resolution, overrides and located errors.
#![allow(clippy::needless_range_loop)] // joint-indexed math

use skind::control::behaviour::{Behaviour, Preset};

fn minimal() -> String {
    std::fs::read_to_string("config/minimal.toml").unwrap()
}

fn with_control(extra: &str) -> String {
    minimal().replace("[control]\nbehaviour = \"reactive\"", extra)
}

#[test]
fn minimal_config_gives_the_reactive_preset_with_its_defaults() {
    let cfg = skind::config::load("config/minimal.toml").unwrap();
    let p = cfg.behaviour();
    assert_eq!(p.preset, Preset::Reactive);
    assert_eq!(p.weights, Preset::Reactive.weights());
    assert_eq!(p.damping, Preset::Reactive.damping());
    assert_eq!(p.resolver.friction, Preset::Reactive.friction());
    assert!((p.period - 0.002).abs() < 1e-15);
    assert_eq!(p.limits.q_max, [2.0 * core::f64::consts::PI - 0.05; 6], "the robot's limits less position_margin");
    let _ = Behaviour::new(cfg.robot(), cfg.behaviour());
}

#[test]
fn every_value_is_overridable() {
    let text = with_control(
        "[control]\nbehaviour = \"joint-spline\"\nq_g = [0.1, -1.5, 1.2, -1.0, -1.5, 0.0]\nt_f = 4.0\n\
         [control.weights]\nskin = 0.5\ndamping = 2.0\n\
         [control.gains]\ndamping = [1.0, 1.0, 1.0, 0.1, 0.1, 0.1]\nk_d = [5.0, 5.0, 5.0, 1.0, 1.0, 1.0]\nt_b = 1.5\n\
         [control.resolver]\nfriction = [2.0, 2.0, 2.0, 0.2, 0.2, 0.2]\nki_v = 10.0\n\
         [control.limits]\nfilter_hz = 40.0\nqd_max = [0.5, 0.5, 0.5, 1.0, 1.0, 1.0]\nq_min = [-3.0, -3.0, -3.0, -3.0, -3.0, -3.0]\n",
    );
    let cfg = skind::config::parse(&text, "config/minimal.toml").unwrap_or_else(|e| panic!("{e:?}"));
    let p = cfg.behaviour();
    assert_eq!(p.preset, Preset::JointSpline);
    assert_eq!(p.q_g, Some([0.1, -1.5, 1.2, -1.0, -1.5, 0.0]));
    assert_eq!(p.t_f, 4.0);
    assert_eq!((p.weights.skin, p.weights.joint, p.weights.damping), (0.5, 1.0, 2.0));
    assert_eq!(p.damping[3], 0.1);
    assert_eq!(p.gains.k_d[0], 5.0);
    assert_eq!(p.gains.t_b, 1.5);
    assert_eq!(p.resolver.friction[0], 2.0);
    assert_eq!(p.resolver.ki_v, 10.0);
    assert_eq!(p.limits.filter_hz, 40.0);
    assert_eq!(p.limits.qd_max[0], 0.5);
    assert_eq!(p.limits.q_min[0], -3.0);
}

fn error_for(extra: &str, key: &str) -> (String, usize) {
    let text = with_control(extra);
    let errs = skind::config::parse(&text, "config/minimal.toml").expect_err("must be rejected");
    let e = errs.0.iter().find(|e| e.key == key).unwrap_or_else(|| panic!("no error at {key}: {errs:?}"));
    (e.message.clone(), e.line)
}

/// q_d and q_g must lie inside the soft limits the arm is held within, not only the robot's: a
/// target inside the margin band, or beyond an explicit soft limit, could never be reached.
#[test]
fn targets_beyond_the_soft_limits_are_located() {
    // The robot's limit is 2 pi; the default soft limit 2 pi - 0.05.
    let (m, _) =
        error_for("[control]\nbehaviour = \"joint-compliant\"\nq_d = [6.26, 0.0, 0.0, 0.0, 0.0, 0.0]\n", "control.q_d");
    assert!(m.contains("joint 1 of q_d is 6.26 rad, outside the soft limits"), "{m}");
    assert!(m.contains("the robot's limits less position_margin"), "{m}");
    let (m, _) = error_for(
        "[control]\nbehaviour = \"joint-spline\"\nq_g = [0.0, -1.5, 1.2, -1.0, -1.5, 0.0]\n\
         [control.limits]\nq_min = [-3.0, -1.0, -3.0, -3.0, -3.0, -3.0]\n",
        "control.q_g",
    );
    assert!(m.contains("joint 2 of q_g is -1.5 rad, outside the soft limits [-1, "), "{m}");
    assert!(m.contains("q_min / q_max"), "{m}");
    // Just inside is fine.
    let ok = with_control("[control]\nbehaviour = \"joint-compliant\"\nq_d = [6.2, 0.0, 0.0, 0.0, 0.0, 0.0]\n");
    assert!(skind::config::parse(&ok, "config/minimal.toml").is_ok());
}

#[test]
fn bad_values_are_located_with_what_is_allowed() {
    let (m, _) = error_for("[control]\nbehaviour = \"joint-spline\"\n", "control.behaviour");
    assert!(m.contains("q_g"), "{m}");
    let (m, line) = error_for("[control]\nbehaviour = \"reactive\"\n[control.gains]\nmu = -1.0\n", "control.gains.mu");
    assert!(m.contains("in (0, 1000] s/rad"), "{m}");
    assert!(line > 0);
    let (m, _) = error_for(
        "[control]\nbehaviour = \"reactive\"\n[control.limits]\nfilter_hz = 300.0\n",
        "control.limits.filter_hz",
    );
    assert!(m.contains("250"), "{m}");
    let (m, _) = error_for(
        "[control]\nbehaviour = \"reactive\"\n[control.limits]\nqd_max = [4.0, 1.0, 1.0, 1.0, 1.0, 1.0]\n",
        "control.limits.qd_max",
    );
    assert!(m.contains("exceeds the robot's limit"), "{m}");
    let (m, _) =
        error_for("[control]\nbehaviour = \"joint-compliant\"\nq_d = [0.0, 0.0, 9.0, 0.0, 0.0, 0.0]\n", "control.q_d");
    assert!(m.contains("joint 3"), "{m}");
    let (m, _) =
        error_for("[control]\nbehaviour = \"reactive\"\n[control.weights]\nskin = nan\n", "control.weights.skin");
    assert!(m.contains("finite"), "{m}");
    let (m, _) = error_for("[control]\nbehaviour = \"dancing\"\n", "control.behaviour");
    assert!(m.contains("kinesthetic"), "{m}");
}

/// Weights that let an untouched arm move are refused (a review measured, before: gravity 0 let
/// the kinesthetic arm's shoulder fall 1.89 rad in 3 s, gravity 0.9 sank it 0.2 rad, damping
/// -0.1 ran every joint away at the velocity clamp).
#[test]
fn fusion_weights_that_move_an_untouched_arm_are_refused() {
    for (weights, key, says) in [
        ("gravity = 0.0", "control.weights.gravity", "must be 1"),
        ("gravity = 0.9", "control.weights.gravity", "must be 1"),
        ("damping = -0.1", "control.weights.damping", "in [0, 10]"),
        ("skin = -1.0", "control.weights.skin", "in [0, 10]"),
        ("joint = -1.0", "control.weights.joint", "in [0, 10]"),
        ("damping = 0.0", "control.weights.damping", "coast"),
    ] {
        let text = format!("[control]\nbehaviour = \"kinesthetic\"\n[control.weights]\n{weights}\n");
        let (m, line) = error_for(&text, key);
        assert!(m.contains(says), "{weights}: {m}");
        assert!(line > 0, "{weights}");
    }
    // The reactive preset keeps its friction D_f at a zero damping weight; joint-compliant has
    // its joint controller; a gravity weight of exactly 1 is fine.
    for (behaviour, weights) in
        [("reactive", "damping = 0.0"), ("joint-compliant", "damping = 0.0"), ("kinesthetic", "gravity = 1.0")]
    {
        let text = with_control(&format!("[control]\nbehaviour = \"{behaviour}\"\n[control.weights]\n{weights}\n"));
        assert!(skind::config::parse(&text, "config/minimal.toml").is_ok(), "{behaviour} {weights}");
    }
    // Zero friction on a joint of the reactive preset, with a zero damping weight, coasts.
    let (m, _) = error_for(
        "[control]\nbehaviour = \"reactive\"\n[control.weights]\ndamping = 0.0\n[control.resolver]\nfriction = [10.0, 10.0, 5.0, 1.0, 1.0, 0.0]\n",
        "control.weights.damping",
    );
    assert!(m.contains("joint 6"), "{m}");
}

#[test]
fn presets_switch_at_run_time_without_a_jump() {
    let cfg = skind::config::load("config/minimal.toml").unwrap();
    let mut b = Behaviour::new(cfg.robot(), cfg.behaviour());
    let q = [0.5, -1.5, 1.2, -1.0, -1.5, 0.0];
    b.reset(&q, &[0.0; 6]);
    for k in 0..100 {
        b.tick(k as f64 * 0.002, 0.002, &q, &[0.0; 6], &[0.0; 6]);
    }
    b.set_preset(Preset::JointCompliant);
    assert_eq!(b.preset(), Preset::JointCompliant);
    let cmd = b.tick(0.2, 0.002, &q, &[0.0; 6], &[0.0; 6]);
    assert_eq!(b.q_d(), q, "q_d re-anchored at the virtual robot's position");
    assert!(cmd.qd_cmd.iter().all(|v| v.abs() < 1e-9), "{:?}", cmd.qd_cmd);
}
