//! The example configurations load; broken ones give located errors.

#[test]
fn minimal_config_loads() {
    let cfg = skind::config::load("config/minimal.toml").expect("minimal.toml is valid");
    assert_eq!(cfg.skin.cells.len(), 4);
    assert_eq!(cfg.robot.name, "ur5");
    let c2 = &cfg.skin.cells[1];
    assert!((c2.normal() - nalgebra::Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
}

#[test]
fn negative_threshold_is_located() {
    let text = std::fs::read_to_string("config/minimal.toml").unwrap().replace("f_c_th = 0.015", "f_c_th = -1.0");
    let errs = skind::config::parse(&text, "config/minimal.toml").unwrap_err();
    let e = errs.0.iter().find(|e| e.key == "thresholds.f_c_th").expect("error names the key");
    let line = text.lines().position(|l| l.starts_with("f_c_th")).unwrap() + 1;
    assert_eq!(e.line, line);
    assert_eq!(e.column, 1);
}
