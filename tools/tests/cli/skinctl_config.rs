//! `skinctl check-config` and `skinctl layout` as a user runs them.

use std::process::Command;

fn skinctl() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_skinctl"));
    c.current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."));
    c
}

#[test]
fn check_config_accepts_both_examples() {
    for file in ["config/tomm-right-arm.toml", "config/minimal.toml"] {
        let out = skinctl().args(["check-config", file]).output().unwrap();
        assert!(out.status.success(), "{file}: {}", String::from_utf8_lossy(&out.stderr));
        let text = String::from_utf8(out.stdout).unwrap();
        assert!(text.contains(": ok"));
        assert!(text.contains("robot      ur5"));
        // Values as the config spells them.
        assert!(text.contains("recovery auto"), "{text}");
    }
    let out = skinctl().args(["check-config", "config/tomm-right-arm.toml"]).output().unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("253 cells"), "{text}");
    assert!(text.contains("link 2: 120, link 3: 99, link 4: 20, link 5: 14"), "{text}");
}

/// `skinctl check-config` on minimal.toml with `edits` (each `from` occurs in it), written as
/// `broken.toml` in a directory of its own.
fn check_minimal_with(name: &str, edits: &[(&str, &str)]) -> std::process::Output {
    let dir = std::env::temp_dir().join(format!("skinctl-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/minimal.toml")).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "{from}");
        text = text.replace(from, to);
    }
    let file = dir.join("broken.toml");
    std::fs::write(&file, text).unwrap();
    let out = skinctl().arg("check-config").arg(&file).output().unwrap();
    std::fs::remove_dir_all(&dir).ok();
    out
}

#[test]
fn check_config_rejects_a_broken_file_with_located_errors() {
    let out = check_minimal_with("check", &[("q_e_th = 0.0005", "q_e_th = -0.1"), ("link = 5", "link = 9")]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("broken.toml:"), "{err}");
    assert!(err.contains("`thresholds.q_e_th`"), "{err}");
    assert!(err.contains("`skin.cell[3].link`: link index k must be 1..=6"), "{err}");
    assert!(err.contains("2 error(s)"), "{err}");
}

/// `cells_file = "/dev/zero"` (a file that never ends) fails at once, naming the key, the path and
/// what is wrong.
#[test]
fn check_config_refuses_a_device_as_cells_file() {
    let dir = std::env::temp_dir().join(format!("skinctl-check-dev-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tomm-right-arm.toml"))
        .unwrap()
        .replace("cells_file = \"tomm-right-arm.cells.toml\"", "cells_file = \"/dev/zero\"");
    let file = dir.join("zero.toml");
    std::fs::write(&file, text).unwrap();
    let out = skinctl().arg("check-config").arg(&file).output().unwrap();
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(
        err.contains("`skin.cells_file`: /dev/zero: cannot read the file: it is a character device; a cells file must be a regular file"),
        "{err}"
    );
    assert!(err.contains("1 error(s)"), "{err}");
}

#[test]
fn committed_tomm_cell_table_is_the_layout_routines_output() {
    let out = skinctl().args(["layout", "--preset", "tomm-right-arm"]).output().unwrap();
    assert!(out.status.success());
    let committed =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tomm-right-arm.cells.toml")).unwrap();
    assert!(
        String::from_utf8(out.stdout).unwrap() == committed,
        "config/tomm-right-arm.cells.toml differs from `skinctl layout --preset tomm-right-arm`: regenerate it"
    );
}

#[test]
fn dense_layout_loads_as_a_cell_table() {
    let dir = std::env::temp_dir().join(format!("skinctl-dense-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cells = dir.join("dense.cells.toml");
    let out = skinctl().args(["layout", "--preset", "dense", "--cells", "1260", "--out"]).arg(&cells).output().unwrap();
    assert!(out.status.success());
    let main = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/tomm-right-arm.toml"))
        .unwrap()
        .replace("tomm-right-arm.cells.toml", "dense.cells.toml");
    let cfg = skind::config::parse(&main, dir.join("dense.toml"));
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(cfg.expect("dense layout is a valid cell table").skin().cells.len(), 1260);
}

/// Five errors of different kinds (a typo'd key and the key it misses, a wrong type, a value out
/// of range, an unknown key in another table) are all reported in one run, in the file's order.
#[test]
fn check_config_reports_every_error_of_a_file_in_one_run() {
    let out = check_minimal_with(
        "check-all",
        &[
            ("f_c_th = 0.015", "f_c_thh = 0.015"),
            ("f_p_th = 0.05 ", "f_p_th = -0.05 "),
            ("alpha_c = 40.0", "alpha_c = 1e300"),
            ("alpha_p = 5.0", "alpha_p = \"five\""),
            ("period_us = 2000", "period_us = 2000\nperiod_ms = 2"),
        ],
    );
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8(out.stderr).unwrap();
    for needle in [
        "`thresholds`: missing field `f_c_th`",
        "`thresholds.f_c_thh`: unknown field",
        "`thresholds.f_p_th`: must be a finite number in [0,",
        "`gains.alpha_c`: must be a finite number in [0, 200]",
        "`gains.alpha_p`: invalid type: string \"five\", expected a number",
        "`runtime.period_ms`: unknown field",
    ] {
        assert!(err.contains(needle), "{needle} missing:\n{err}");
    }
    assert!(err.contains("broken.toml: 6 error(s)"), "{err}");
}
