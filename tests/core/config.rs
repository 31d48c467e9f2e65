//! The example configurations load; broken ones are rejected with located, explained errors.

use skind::config::{self, ConfigError};

const MINIMAL: &str = "config/minimal.toml";

fn minimal() -> String {
    std::fs::read_to_string(MINIMAL).unwrap()
}

/// Replaces `from` (which must occur exactly once) and returns the errors of the result.
fn errors_with(from: &str, to: &str) -> (String, Vec<ConfigError>) {
    let text = minimal();
    assert_eq!(text.matches(from).count(), 1, "`{from}` occurs once in minimal.toml");
    let text = text.replace(from, to);
    let errs = config::parse(&text, MINIMAL).expect_err("the broken config is rejected").0;
    (text, errs)
}

fn line_of(text: &str, needle: &str) -> usize {
    text.lines().position(|l| l.contains(needle)).expect("needle present") + 1
}

#[test]
fn example_configs_load() {
    let cfg = config::load(MINIMAL).expect("minimal.toml is valid");
    assert_eq!(cfg.skin().cells.len(), 4);
    assert_eq!(cfg.robot().name, "ur5");
    let c2 = &cfg.skin().cells[1];
    assert!((c2.normal() - nalgebra::Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);

    let tomm = config::load("config/tomm-right-arm.toml").expect("tomm-right-arm.toml is valid");
    assert_eq!(tomm.skin().cells.len(), 253);
    assert!(tomm.skin().cells.iter().all(|c| (2..=5).contains(&c.link)));
    assert!(tomm.skin().cells.iter().all(|c| c.box_id == 1));
}

#[test]
fn negative_threshold_names_key_line_and_range() {
    let (text, errs) = errors_with("f_c_th = 0.015", "f_c_th = -1.0");
    let e = errs.iter().find(|e| e.key == "thresholds.f_c_th").expect("error names the key");
    assert_eq!((e.line, e.column), (line_of(&text, "f_c_th = -1.0"), 1));
    assert!(e.message.contains("must be a finite number in [0, 30] ("), "says what is allowed: {}", e.message);
    assert!(e.to_string().starts_with("config/minimal.toml:"), "names the file: {e}");
}

#[test]
fn unknown_key_is_located() {
    let (text, errs) = errors_with("alpha_p = 5.0", "alpha_p = 5.0\nalpha_q = 1.0");
    assert_eq!(errs.len(), 1);
    assert_eq!(errs[0].line, line_of(&text, "alpha_q"));
    assert!(errs[0].message.contains("unknown field `alpha_q`"), "{}", errs[0].message);
    assert!(errs[0].message.contains("alpha_c"), "lists the allowed keys: {}", errs[0].message);
}

#[test]
fn wrong_type_is_located() {
    let (text, errs) = errors_with("period_us = 2000", "period_us = \"fast\"");
    assert_eq!(errs.len(), 1);
    assert_eq!(errs[0].line, line_of(&text, "period_us = \"fast\""));
    assert!(errs[0].message.contains("expected a non-negative integer"), "{}", errs[0].message);
    assert_eq!(errs[0].key, "runtime.period_us", "the full key path, as the value checks name it");
}

/// The rest settings: a rest period too long for the heartbeat check, a huge quiet time (no
/// overflow), a bad velocity: each a located error that says what is allowed.
#[test]
fn rest_settings_out_of_range_are_located() {
    let (text, errs) = errors_with(
        "period_us = 2000",
        "period_us = 2000\nrest_period_ms = 400\nrest_after_ms = 9223372036854775807\nrest_velocity = -1.0",
    );
    let period = errs.iter().find(|e| e.key == "runtime.rest_period_ms").expect("rest period error");
    assert_eq!(period.line, line_of(&text, "rest_period_ms = 400"), "{period:?}");
    assert!(period.message.contains("half of heartbeat_timeout_ms (250 ms)"), "{}", period.message);
    let after = errs.iter().find(|e| e.key == "runtime.rest_after_ms").expect("rest after error");
    assert!(after.message.contains("at most 10000 ms"), "{}", after.message);
    let v = errs.iter().find(|e| e.key == "runtime.rest_velocity").expect("rest velocity error");
    assert!(v.message.contains("(0, 0.01] rad/s"), "{}", v.message);
    // 0 turns the rest off and is valid.
    let ok = minimal().replace("period_us = 2000", "period_us = 2000\nrest_period_ms = 0");
    assert!(config::parse(&ok, MINIMAL).is_ok());
}

/// The fault ramp and the controlled stop decelerate at `fault_deceleration`: at most speedj's
/// 40 rad/s^2 (above it the stop's bounds would cross); above the conditioning's accel_max is
/// allowed (a fault may brake harder than normal motion).
#[test]
fn the_fault_deceleration_is_at_most_speedjs_limit() {
    for bad in ["50.0", "0.0", "-1.0", "nan"] {
        let (text, errs) = errors_with("period_us = 2000", &format!("period_us = 2000\nfault_deceleration = {bad}"));
        let e = errs.iter().find(|e| e.key == "runtime.fault_deceleration").expect("fault deceleration error");
        assert_eq!(e.line, line_of(&text, "fault_deceleration ="), "{e:?}");
        assert!(e.message.contains("(0, 40] rad/s^2"), "{bad}: {}", e.message);
        assert_eq!(errs.len(), 1, "{errs:?}");
    }
    for ok in ["40.0", "6.0", "0.5"] {
        let text = minimal().replace("period_us = 2000", &format!("period_us = 2000\nfault_deceleration = {ok}"));
        assert!(config::parse(&text, MINIMAL).is_ok(), "{ok}");
    }
}

/// `[control.limits] accel_max`: the arm follows the command at speedj's `[rtde] acceleration`
/// and no faster, and the soft limits brake at accel_max counting on it following, so accel_max
/// may not exceed it (4 rad/s^2 in minimal.toml; 40, speedj's limit, where that is itself out of
/// range). `lag_periods` is 0..=16.
#[test]
fn an_acceleration_limit_above_the_speedj_acceleration_is_refused() {
    let limits = |a: &str| format!("[control.limits]\naccel_max = [4.0, 4.0, {a}, 4.0, 4.0, 4.0]\n");
    for (rtde, a, most) in
        [("", "4.5", "at most 4 ([rtde] acceleration"), ("acceleration = 50.0\n", "41.0", "at most 40 (speedj's limit")]
    {
        let text = format!("{}\n{}", minimal().replace("[rtde]\n", &format!("[rtde]\n{rtde}")), limits(a));
        let errs = config::parse(&text, MINIMAL).expect_err("refused").0;
        let e = errs.iter().find(|e| e.key.starts_with("control.limits.accel_max")).expect("accel_max error");
        assert!(e.message.contains("joint 3") && e.message.contains(most), "{}", e.message);
        assert_eq!(errs.len(), if rtde.is_empty() { 1 } else { 2 }, "{errs:?}");
    }
    let text = format!("{}\n{}", minimal(), limits("4.0"));
    assert!(config::parse(&text, MINIMAL).is_ok());
    let text = format!("{}\n{}", minimal().replace("[rtde]\n", "[rtde]\nacceleration = 20.0\n"), limits("20.0"));
    assert!(config::parse(&text, MINIMAL).is_ok());

    let lag = |n: usize| format!("{}\n[control.limits]\nlag_periods = {n}\n", minimal());
    assert!(config::parse(&lag(16), MINIMAL).is_ok());
    let errs = config::parse(&lag(17), MINIMAL).expect_err("refused").0;
    assert!(errs.len() == 1 && errs[0].key == "control.limits.lag_periods", "{errs:?}");
    assert!(errs[0].message.contains("0..=16 control periods, got 17"), "{}", errs[0].message);
}

/// The box set-up the daemon commands (SET_RATE, SET_THRESHOLD): a whole rate, a force
/// threshold a change can exceed; the defaults when left out.
#[test]
fn box_rate_and_event_thresholds_are_checked() {
    let (text, errs) = errors_with(
        "sample_rate_hz = 250.0",
        "sample_rate_hz = 333.3\nevent_delta_force = 1023\nevent_delta_proximity = 40",
    );
    let rate = errs.iter().find(|e| e.key == "skin.sample_rate_hz").expect("rate error");
    assert_eq!(rate.line, line_of(&text, "sample_rate_hz = 333.3"));
    assert!(rate.message.contains("whole number of Hz"), "{}", rate.message);
    let force = errs.iter().find(|e| e.key == "skin.event_delta_force").expect("force threshold error");
    assert_eq!(force.line, line_of(&text, "event_delta_force = 1023"));
    assert!(force.message.contains("below 1023"), "{}", force.message);
    assert_eq!(errs.len(), 2, "the proximity threshold is valid: {errs:?}");

    let cfg = config::load(MINIMAL).unwrap();
    assert_eq!((cfg.skin().event_delta_force, cfg.skin().event_delta_proximity), (5, 96), "the defaults");
    let text = minimal().replace("sample_rate_hz = 250.0", "sample_rate_hz = 500\nevent_delta_force = 12");
    let cfg = config::parse(&text, MINIMAL).unwrap();
    assert_eq!(
        (cfg.skin().sample_rate_hz, cfg.skin().event_delta_force, cfg.skin().event_delta_proximity),
        (500.0, 12, 96)
    );
}

/// The RTDE link thread's priority: a SCHED_FIFO priority below the control thread's, or 0.
#[test]
fn the_link_priority_is_below_the_control_threads() {
    assert_eq!(config::parse(&minimal(), MINIMAL).unwrap().runtime().link_priority, 70, "default");
    let (text, errs) = errors_with(
        "period_us = 2000",
        "period_us = 2000
rt_priority = 60
link_priority = 60",
    );
    let e = errs.iter().find(|e| e.key == "runtime.link_priority").expect("link priority error");
    assert_eq!(e.line, line_of(&text, "link_priority = 60"), "{e:?}");
    assert!(e.message.contains("below the control thread's rt_priority 60"), "{}", e.message);
    let (_, errs) = errors_with(
        "period_us = 2000",
        "period_us = 2000
link_priority = 100",
    );
    let e = errs.iter().find(|e| e.key == "runtime.link_priority").expect("range error");
    assert!(e.message.contains("1..=99 (0: normal scheduling), got 100"), "{}", e.message);
    for ok in ["link_priority = 0", "link_priority = 1", "link_priority = 79"] {
        let text = minimal().replace(
            "period_us = 2000",
            &format!(
                "period_us = 2000
{ok}"
            ),
        );
        assert!(config::parse(&text, MINIMAL).is_ok(), "{ok}");
    }
}

/// The hold watchdog may not be faster than the run watchdog (stale_after_ms).
#[test]
fn a_hold_watchdog_faster_than_the_run_watchdog_is_located() {
    let (text, errs) = errors_with("[rtde]", "[rtde]\nhold_watchdog_ms = 20");
    let e = errs.iter().find(|e| e.key == "rtde.hold_watchdog_ms").expect("hold watchdog error");
    assert_eq!(e.line, line_of(&text, "hold_watchdog_ms = 20"), "{e:?}");
    assert!(e.message.contains("between stale_after_ms (50 ms) and 10000 ms, got 20"), "{}", e.message);
    let ok = minimal().replace("[rtde]", "[rtde]\nhold_watchdog_ms = 50");
    assert!(config::parse(&ok, MINIMAL).is_ok());
}

/// Soft limits keep `position_margin` from the robot's limits: by default (the robot's limits
/// narrowed by it), and an explicit one closer than that is a located error.
#[test]
fn soft_limits_keep_the_position_margin_from_the_robots_limits() {
    let cfg = config::parse(&minimal(), MINIMAL).unwrap();
    let params = cfg.behaviour();
    let two_pi = 2.0 * std::f64::consts::PI;
    assert_eq!(cfg.file().control.limits.position_margin, 0.05);
    assert_eq!((params.limits.q_min[0], params.limits.q_max[0]), (-two_pi + 0.05, two_pi - 0.05));

    let too_close = "[control.limits]\nq_max = [6.26, 3.0, 3.0, 3.0, 3.0, 3.0]";
    let (text, errs) = errors_with(
        "[control]\nbehaviour = \"reactive\"",
        &format!("[control]\nbehaviour = \"reactive\"\n{too_close}"),
    );
    let e = errs.iter().find(|e| e.key == "control.limits.q_max").expect("soft limit error");
    assert_eq!(e.line, line_of(&text, "q_max = [6.26"), "{e:?}");
    assert!(
        e.message.contains("joint 1: soft limit 6.26 rad lies outside")
            && e.message.contains("position_margin (0.05 rad)"),
        "{}",
        e.message
    );

    let (text, errs) = errors_with(
        "[control]\nbehaviour = \"reactive\"",
        "[control]\nbehaviour = \"reactive\"\n[control.limits]\nposition_margin = -0.1",
    );
    let e = errs.iter().find(|e| e.key == "control.limits.position_margin").expect("margin error");
    assert_eq!(e.line, line_of(&text, "position_margin = -0.1"), "{e:?}");
}

/// Twice per rest period, at least three times per hold watchdog period, never below 1 ms.
#[test]
fn the_hold_exchange_feeds_the_hold_watchdog_and_halves_the_rest_period() {
    use std::time::Duration;
    let rtde = skind::rtde::RtdeParams::default(); // hold watchdog 500 ms
    assert_eq!(rtde.hold_exchange_period(200), Duration::from_millis(100));
    assert_eq!(rtde.hold_exchange_period(1000), Duration::from_micros(166_666));
    assert_eq!(rtde.hold_exchange_period(1), Duration::from_millis(1));
}

#[test]
fn non_positive_period_is_rejected() {
    let (text, errs) = errors_with("period_us = 2000", "period_us = 0");
    let e = errs.iter().find(|e| e.key == "runtime.period_us").expect("period error");
    assert_eq!(e.line, line_of(&text, "period_us = 0"));
    assert!(e.message.contains("positive"));
}

#[test]
fn link_above_dof_and_non_unit_rotation_are_located_on_their_rows() {
    let text = minimal().replacen("link = 5", "link = 7", 1).replacen(
        "rotation = [1.0, 0.0, 0.0, 0.0]        # normal = +z",
        "rotation = [1.0, 0.1, 0.0, 0.0]        # normal = +z",
        1,
    );
    let errs = config::parse(&text, MINIMAL).unwrap_err().0;
    let link = errs.iter().find(|e| e.key == "skin.cell[3].link").expect("link error on the 4th cell");
    assert_eq!(link.line, line_of(&text, "link = 7"));
    assert!(link.message.contains("1..=6"));
    let rot = errs.iter().find(|e| e.key == "skin.cell[0].rotation").expect("rotation error on the 1st cell");
    assert_eq!(rot.line, line_of(&text, "rotation = [1.0, 0.1"));
    assert!(rot.message.contains("unit quaternion"));
}

#[test]
fn duplicate_cell_ids_are_rejected() {
    let (text, errs) = errors_with("id = 4\n", "id = 2\n");
    let e = errs.iter().find(|e| e.key == "skin.cell[3].id").expect("duplicate id error");
    assert!(e.message.contains("duplicate cell id 2"));
    assert_eq!(e.line, text.lines().enumerate().filter(|(_, l)| *l == "id = 2").nth(1).unwrap().0 + 1);
}

#[test]
fn every_error_is_reported_at_once() {
    let text = minimal().replace("f_z_th = 0.2", "f_z_th = -0.2").replace("alpha_c = 40.0", "alpha_c = -40.0");
    let errs = config::parse(&text, MINIMAL).unwrap_err().0;
    assert_eq!(errs.len(), 2, "{errs:?}");
}

#[test]
fn errors_in_a_cells_file_point_into_that_file() {
    let dir = std::env::temp_dir().join(format!("skind-config-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cells =
        std::fs::read_to_string("config/tomm-right-arm.cells.toml").unwrap().replacen("link = 3", "link = 0", 1);
    std::fs::write(dir.join("tomm-right-arm.cells.toml"), &cells).unwrap();
    let main = std::fs::read_to_string("config/tomm-right-arm.toml").unwrap();
    let errs = config::parse(&main, dir.join("arm.toml")).unwrap_err().0;
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert!(errs[0].file.ends_with("tomm-right-arm.cells.toml"));
    assert_eq!(errs[0].line, line_of(&cells, "link = 0"));
    assert!(errs[0].key.starts_with("cell[") && errs[0].key.ends_with("].link"));
}

#[test]
fn missing_file_is_a_clear_error() {
    let errs = config::load("config/no-such-arm.toml").unwrap_err();
    assert!(errs.to_string().contains("cannot read the file"));
}

/// A serde error about a missing top-level table has no place in the file: it is not reported
/// under the file's first line (a comment) as its key.
#[test]
fn a_missing_section_is_not_reported_under_a_comment_line() {
    let text = minimal();
    let i = text.find("[gains]").unwrap();
    let j = i + text[i..].find("\n\n").expect("a blank line after [gains]");
    let text = format!("{}{}", &text[..i], &text[j..]);
    let errs = config::parse(&text, MINIMAL).unwrap_err().0;
    assert_eq!(errs.len(), 1, "{errs:?}");
    let e = &errs[0];
    assert!(e.message.contains("missing field `gains`"), "{e}");
    assert_eq!((e.key.as_str(), e.line), ("", 0), "no key and no line: {e}");
    assert_eq!(e.to_string(), "config/minimal.toml: missing field `gains`");
    // A field missing from a table is reported under that table.
    let text = minimal();
    let line = text.lines().find(|l| l.starts_with("alpha_p")).unwrap();
    let errs = config::parse(&text.replace(line, ""), MINIMAL).unwrap_err().0;
    assert!(errs[0].message.contains("missing field `alpha_p`"), "{}", errs[0]);
    assert_eq!(errs[0].key, "gains", "{}", errs[0]);
}

/// A bad element on its own line of a multi-line array is reported under the array's key path,
/// at the element's line.
#[test]
fn a_bad_element_of_a_multiline_array_names_the_array_key() {
    let (text, errs) =
        errors_with("translation = [-0.20, 0.0, 0.06]", "translation = [\n  -0.20,\n  \"x\",\n  0.06,\n]");
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!(errs[0].key, "skin.cell[0].translation[1]", "{}", errs[0]);
    assert_eq!(errs[0].line, line_of(&text, "\"x\","));
}

/// Each UDP box binds its listen address: two boxes on one address would fail at start
/// (EADDRINUSE), so the config is refused, naming both boxes.
#[test]
fn two_boxes_on_one_listen_address_are_refused() {
    let (text, errs) = errors_with(
        "# Cell pose",
        "[[skin.box]]\nid = 2\nlisten = \"127.0.0.1:50100\"\nsource = \"127.0.0.2\"\n\n# Cell pose",
    );
    assert_eq!(errs.len(), 1, "{errs:?}");
    let e = &errs[0];
    assert_eq!(e.key, "skin.box[1].listen");
    assert_eq!(e.line, text.lines().position(|l| l == "listen = \"127.0.0.1:50100\"").unwrap() + 1);
    assert!(e.message.contains("boxes 1 and 2 both listen on 127.0.0.1:50100"), "{e}");
    // Another port, or port 0 (the kernel picks a free one for each), is fine.
    let ok = minimal().replace(
        "# Cell pose",
        "[[skin.box]]\nid = 2\nlisten = \"127.0.0.1:50102\"\nsource = \"127.0.0.2\"\n\n# Cell pose",
    );
    config::parse(&ok, MINIMAL).expect("two boxes on two ports");
    let any = ok.replace("127.0.0.1:50102", "127.0.0.1:0").replace("127.0.0.1:50100", "127.0.0.1:0");
    config::parse(&any, MINIMAL).expect("two boxes on port 0");
}

/// Each timeout must cover at least two periods of what it supervises, else the daemon faults on
/// every frame or state: data-mode frames at 5 Hz (200 ms) against skin_silence_ms = 100, robot
/// states at 10 Hz (100 ms) against stale_after_ms = 50. Each message names both keys.
#[test]
fn timeouts_shorter_than_the_period_they_supervise_are_refused() {
    let (_, errs) = errors_with("sample_rate_hz = 250.0", "sample_rate_hz = 5.0");
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!(errs[0].key, "runtime.skin_silence_ms");
    let m = &errs[0].message;
    assert!(m.contains("at least two sample periods, 400 ms") && m.contains("skin.sample_rate_hz = 5"), "{m}");
    let ok = minimal()
        .replace("sample_rate_hz = 250.0", "sample_rate_hz = 5.0")
        .replace("period_us = 2000", "period_us = 2000\nskin_silence_ms = 400");
    config::parse(&ok, MINIMAL).expect("skin_silence_ms = 400 covers two 200 ms frames");

    let (_, errs) = errors_with("frequency = 500.0", "frequency = 10.0");
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!(errs[0].key, "rtde.stale_after_ms");
    let m = &errs[0].message;
    assert!(m.contains("at least two robot-state periods, 200 ms") && m.contains("rtde.frequency = 10 Hz"), "{m}");
    // A CB3 sends at most 125 Hz (8 ms), whatever frequency asks for: 16 ms is the least.
    let (_, errs) = errors_with("frequency = 500.0", "frequency = 500.0\nstale_after_ms = 15");
    let m = &errs[0].message;
    assert!(m.contains("at least two robot-state periods, 16 ms"), "{m}");
    assert!(m.contains("on a CB3 controller (robot.model = \"ur5\") (at most 125 Hz) a state comes every 8 ms"), "{m}");
    let ok = minimal().replace("frequency = 500.0", "frequency = 500.0\nstale_after_ms = 16");
    config::parse(&ok, MINIMAL).expect("16 ms covers two CB3 periods");
}

/// An e-Series controller streams robot states at up to 500 Hz (2 ms): with rtde.frequency = 500,
/// stale_after_ms = 10 covers five of them and loads; below two periods (4 ms) it is refused with
/// the e-Series rate in the message, not the CB3's.
#[test]
fn an_e_series_config_with_a_10_ms_stale_limit_loads() {
    let e_series = |stale: &str| {
        minimal()
            .replace("model = \"ur5\" ", "model = \"ur5e\"")
            .replace("frequency = 500.0", &format!("frequency = 500.0\nstale_after_ms = {stale}"))
    };
    let text = e_series("10");
    assert!(text.contains("model = \"ur5e\"") && text.contains("stale_after_ms = 10"));
    let c = config::parse(&text, MINIMAL).unwrap_or_else(|e| panic!("{:?}", e.0));
    assert_eq!(c.rtde().stale_after_ms, 10);
    let errs = config::parse(&e_series("3"), MINIMAL).unwrap_err().0;
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!(errs[0].key, "rtde.stale_after_ms");
    let m = &errs[0].message;
    assert!(m.contains("at least two robot-state periods, 4 ms"), "{m}");
    assert!(
        m.contains("e-Series controller (robot.model = \"ur5e\") (at most 500 Hz) a state comes every 2 ms"),
        "{m}"
    );
}

/// A custom model may sit on a CB3: the check assumes the slower 125 Hz and says so.
#[test]
fn a_custom_model_is_held_to_the_cb3_state_rate() {
    let text = minimal()
        .replace("model = \"ur5\" ", "model = \"custom\"")
        .replace("frequency = 500.0", "frequency = 500.0\nstale_after_ms = 10");
    let errs = config::parse(&text, MINIMAL).unwrap_err().0;
    let stale = errs.iter().find(|e| e.key == "rtde.stale_after_ms").unwrap_or_else(|| panic!("{errs:?}"));
    let m = &stale.message;
    assert!(m.contains("at least two robot-state periods, 16 ms"), "{m}");
    assert!(m.contains("assumed for robot.model = \"custom\""), "{m}");
}

/// A box sends a heartbeat every 100 ms (protocol/SPEC.md 3.2): a heartbeat timeout below two
/// of them would fault event mode on one late heartbeat.
#[test]
fn a_heartbeat_timeout_below_two_heartbeat_periods_is_refused() {
    let (_, errs) =
        errors_with("period_us = 2000", "period_us = 2000\nrest_period_ms = 50\nheartbeat_timeout_ms = 150");
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!(errs[0].key, "runtime.heartbeat_timeout_ms");
    assert!(errs[0].message.contains("at least two heartbeat periods, 200 ms"), "{}", errs[0].message);
    let ok = minimal().replace("period_us = 2000", "period_us = 2000\nrest_period_ms = 50\nheartbeat_timeout_ms = 200");
    config::parse(&ok, MINIMAL).expect("200 ms covers two heartbeats");
}

/// The reviewer's RTDE case: rtde.frequency = 10 in the shipped arm config is refused by the
/// config (stale_after_ms = 50 would report every 100 ms state stale and reconnect for ever).
#[test]
fn a_low_rtde_frequency_is_refused_by_the_config() {
    let text = std::fs::read_to_string("config/tomm-right-arm.toml").unwrap();
    assert!(text.contains("frequency = 500.0"));
    let text = text.replacen("frequency = 500.0", "frequency = 10.0", 1);
    let errs = config::parse(&text, "config/tomm-right-arm.toml").unwrap_err().0;
    assert!(errs.iter().any(|e| e.key == "rtde.stale_after_ms"), "{errs:?}");
}

/// F_c (Alg. 1) sums three clamped normalised channels: with unit scales it stays below 3, so
/// f_c_th = 15 (counts where normalised units belong) would never detect a contact.
#[test]
fn a_force_threshold_no_reading_can_exceed_is_refused() {
    let (text, errs) = errors_with("f_c_th = 0.015", "f_c_th = 15");
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!((errs[0].key.as_str(), errs[0].line), ("thresholds.f_c_th", line_of(&text, "f_c_th = 15")));
    assert!(errs[0].message.contains("above the largest F_c any cell can report (2.9971"), "{}", errs[0].message);
    // A cell with larger scales reaches further: the bound is the table's.
    let scaled = text.replacen(
        "translation = [-0.20, 0.0, 0.06]",
        "translation = [-0.20, 0.0, 0.06]\nscale = [6.0, 6.0, 6.0, 1.0]",
        1,
    );
    config::parse(&scaled, MINIMAL).expect("F_c reaches 17.98 on the scaled cell");
    let (_, errs) = errors_with("f_p_th = 0.05", "f_p_th = 2");
    assert_eq!(errs[0].key, "thresholds.f_p_th");
}

/// A proximity channel reads 0..=65535: no change exceeds 65535, so event mode would never send
/// a proximity event; refused like the force channel's equivalent.
#[test]
fn an_event_delta_proximity_no_change_can_exceed_is_refused() {
    let (_, errs) = errors_with("sample_rate_hz = 250.0", "sample_rate_hz = 250.0\nevent_delta_proximity = 65535");
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!(errs[0].key, "skin.event_delta_proximity");
    assert!(errs[0].message.contains("must be below 65535"), "{}", errs[0].message);
    let ok = minimal().replace("sample_rate_hz = 250.0", "sample_rate_hz = 250.0\nevent_delta_proximity = 65534");
    config::parse(&ok, MINIMAL).expect("65534 can be exceeded");
}

/// A cells file with `cell = []` is refused as an empty inline table is ("no cells").
#[test]
fn an_empty_cells_file_is_refused_like_an_empty_inline_table() {
    let dir = std::env::temp_dir().join(format!("skind-config-empty-cells-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("empty.cells.toml"), "cell = []\n").unwrap();
    let text = minimal();
    let i = text.find("# Cell pose").unwrap();
    let j = text.find("[thresholds]").unwrap();
    let head = text[..i].replace("sample_rate_hz = 250.0", "sample_rate_hz = 250.0\ncells_file = \"empty.cells.toml\"");
    let from_file = config::parse(&format!("{head}{}", &text[j..]), dir.join("arm.toml"));
    std::fs::remove_dir_all(&dir).ok();
    let errs = from_file.expect_err("0 cells from a file").0;
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert!(errs[0].file.ends_with("empty.cells.toml"), "{}", errs[0]);
    assert_eq!(errs[0].key, "cell");
    assert!(errs[0].message.starts_with("no cells"), "{}", errs[0]);
    let inline = config::parse(&format!("{}{}", &text[..i], &text[j..]), MINIMAL).expect_err("0 inline cells").0;
    assert_eq!(inline.len(), 1, "{inline:?}");
    assert!(inline[0].message.starts_with("no cells"), "{}", inline[0]);
}

/// `runtime.queue_capacity`: the ingress queues whole frames, so the queue must take a few of the
/// largest (4 x (148 records + marker) = 596); an absurd size (which would be allocated at start:
/// 10^12 slots are 32 TB) is refused naming the key, not aborted on.
#[test]
fn a_queue_capacity_below_four_frames_or_absurdly_large_is_refused() {
    let (text, errs) = errors_with("period_us = 2000", "period_us = 2000\nqueue_capacity = 1000000000000");
    let e = errs.iter().find(|e| e.key == "runtime.queue_capacity").expect("queue capacity error");
    assert_eq!(e.line, line_of(&text, "queue_capacity = 1000000000000"), "{e:?}");
    assert!(e.message.contains("must be 596..=1048576 records"), "{}", e.message);
    assert!(e.message.contains("got 1000000000000"), "{}", e.message);
    let (_, errs) = errors_with("period_us = 2000", "period_us = 2000\nqueue_capacity = 595");
    assert!(errs.iter().any(|e| e.key == "runtime.queue_capacity"), "one frame short: {errs:?}");
    for ok in [596, 1 << 20] {
        let text = minimal().replace("period_us = 2000", &format!("period_us = 2000\nqueue_capacity = {ok}"));
        assert_eq!(config::parse(&text, MINIMAL).expect("a valid capacity").runtime().queue_capacity, ok);
    }
}

/// A scratch directory of this test process.
fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("skind-config-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// minimal.toml with its inline cells replaced by `cells_file = "{cells_file}"`.
fn with_cells_file(cells_file: &str) -> String {
    let text = minimal();
    let i = text.find("# Cell pose").unwrap();
    let j = text.find("[thresholds]").unwrap();
    let head =
        text[..i].replace("sample_rate_hz = 250.0", &format!("sample_rate_hz = 250.0\ncells_file = \"{cells_file}\""));
    format!("{head}{}", &text[j..])
}

/// The one error of a config whose cells_file is `cells_file`: at `skin.cells_file` in the main
/// file, naming the path.
fn cells_file_error(cells_file: &str, dir: &std::path::Path) -> ConfigError {
    let text = with_cells_file(cells_file);
    let errs = config::parse(&text, dir.join("arm.toml")).expect_err("refused").0;
    assert_eq!(errs.len(), 1, "{errs:?}");
    let e = errs[0].clone();
    assert_eq!((e.key.as_str(), e.line), ("skin.cells_file", line_of(&text, "cells_file =")), "{e}");
    e
}

/// A device as the cells file (`/dev/zero`, which never ends) is refused before a byte is read, and so are a directory and a FIFO (opened without waiting for
/// a writer).
#[test]
fn a_cells_file_that_is_not_a_regular_file_is_refused_without_reading_it() {
    let dir = scratch("special-cells");
    let e = cells_file_error("/dev/zero", &dir);
    assert!(
        e.message.starts_with(
            "/dev/zero: cannot read the file: it is a character device; a cells file must be a regular file"
        ),
        "{e}"
    );
    let e = cells_file_error(".", &dir);
    assert!(e.message.contains("it is a directory"), "{e}");
    let fifo = dir.join("cells.fifo");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let e = cells_file_error("cells.fifo", &dir);
    std::fs::remove_dir_all(&dir).ok();
    assert!(e.message.starts_with(&format!("{}: cannot read the file: it is a FIFO", fifo.display())), "{e}");
}

/// A cells file over its cap (8 MiB: every 14-bit id at 500 bytes a row) and a main file over
/// its own (1 MiB) are refused by size, naming the cap.
#[test]
fn files_over_their_size_cap_are_refused() {
    let dir = scratch("big");
    let big = vec![b'#'; config::MAX_CELLS_BYTES as usize + 1];
    std::fs::write(dir.join("big.cells.toml"), &big).unwrap();
    let e = cells_file_error("big.cells.toml", &dir);
    assert!(e.message.ends_with("the file has 8388609 bytes; a cells file may have at most 8388608 (8 MiB)"), "{e}");
    std::fs::write(dir.join("arm.toml"), format!("{}\n{}", minimal(), "#".repeat(1 << 20))).unwrap();
    let errs = config::load(dir.join("arm.toml")).unwrap_err().0;
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!(errs[0].line, 0);
    assert!(errs[0].message.contains("a configuration file may have at most 1048576 (1 MiB)"), "{}", errs[0]);
}

/// A large table with duplicate ids: one error per duplicate, each at its own line, pointing at
/// the id's first row (also for a third occurrence), found in one pass over the table.
#[test]
fn every_duplicate_id_of_a_large_table_is_located() {
    const ROWS: usize = 12_000;
    let dir = scratch("duplicates");
    // Rows 0..6000 have ids 1..=6000; row 6000 + k repeats the id of row k.
    let mut cells = String::new();
    for n in 0..ROWS {
        let id = n % 6000 + 1;
        cells.push_str(&format!(
            "[[cell]]\nid = {id}\nlink = 3\ntranslation = [-0.2, 0.0, 0.06]\nrotation = [1.0, 0.0, 0.0, 0.0]\n\n"
        ));
    }
    // And a third occurrence of id 1.
    cells.push_str("[[cell]]\nid = 1\nlink = 3\ntranslation = [-0.2, 0.0, 0.06]\nrotation = [1.0, 0.0, 0.0, 0.0]\n");
    std::fs::write(dir.join("dup.cells.toml"), &cells).unwrap();
    let errs = config::parse(&with_cells_file("dup.cells.toml"), dir.join("arm.toml")).unwrap_err().0;
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(errs.len(), ROWS - 6000 + 1, "one error per duplicate");
    // Row n starts at line 6 n + 1; its id is on the next line.
    for (k, e) in errs.iter().enumerate() {
        let row = 6000 + k;
        let first = row % 6000;
        assert_eq!(e.key, format!("cell[{row}].id"));
        assert_eq!(e.line, 6 * row + 2, "{e}");
        assert_eq!(e.message, format!("duplicate cell id {} (first at row {first})", first + 1));
    }
}

/// A cell lies on its link: within the robot's longest link (0.425 m on a UR5) plus 0.1 m of
/// the link's frame: 1e9 m is refused.
#[test]
fn a_cell_far_from_its_link_is_refused() {
    let (text, errs) = errors_with("translation = [0.0, 0.0, 0.05]", "translation = [1e9, 0.0, 0.05]");
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!((errs[0].key.as_str(), errs[0].line), ("skin.cell[3].translation", line_of(&text, "[1e9,")));
    assert!(errs[0].message.contains("at most 0.525 m from the link's frame"), "{}", errs[0]);
    let (_, errs) = errors_with("translation = [0.0, 0.0, 0.05]", "translation = [0.0, 0.0, 0.53]");
    assert_eq!(errs[0].key, "skin.cell[3].translation");
    let ok = minimal().replace("translation = [0.0, 0.0, 0.05]", "translation = [0.0, 0.3, 0.42]");
    assert!(config::parse(&ok, MINIMAL).is_ok(), "0.516 m is on the link");
}

/// Gains and thresholds have physical ranges: alpha_c = 1e300 (F_z of 1e300 N per unit of force)
/// is refused.
#[test]
fn gains_and_thresholds_beyond_their_range_are_refused() {
    let (text, errs) = errors_with("alpha_c = 40.0", "alpha_c = 1e300");
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!((errs[0].key.as_str(), errs[0].line), ("gains.alpha_c", line_of(&text, "alpha_c = 1e300")));
    assert!(errs[0].message.starts_with("must be a finite number in [0, 200] N ("), "{}", errs[0]);
    assert!(errs[0].message.ends_with("got 1e300"), "{}", errs[0]);
    for (from, to, key) in [
        ("f_z_th = 0.2", "f_z_th = 1e308", "thresholds.f_z_th"),
        ("q_e_th = 0.0005", "q_e_th = 3.0", "thresholds.q_e_th"),
        ("alpha_p = 5.0", "alpha_p = 201.0", "gains.alpha_p"),
        (
            "period_us = 2000",
            "period_us = 2000\n[control.gains]\nk_d = [60.0, 1e9, 40.0, 10.0, 10.0, 5.0]",
            "control.gains.k_d",
        ),
    ] {
        let (_, errs) = errors_with(from, to);
        assert_eq!(errs.iter().map(|e| e.key.as_str()).collect::<Vec<_>>(), [key], "{to}: {errs:?}");
    }
    let ok = minimal().replace("alpha_c = 40.0", "alpha_c = 200.0").replace("f_z_th = 0.2", "f_z_th = 50.0");
    assert!(config::parse(&ok, MINIMAL).is_ok(), "the bounds themselves are allowed");
}

/// `runtime.core` must be a CPU of this machine (`core = 99` on a 2-core machine is refused).
#[test]
fn a_core_this_machine_does_not_have_is_refused() {
    let cpus = config::configured_cpus();
    let (text, errs) = errors_with("period_us = 2000", &format!("period_us = 2000\ncore = {cpus}"));
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!((errs[0].key.as_str(), errs[0].line), ("runtime.core", line_of(&text, "core =")));
    let says = format!("core {cpus} does not exist: this machine has {cpus} CPU(s), cores 0..={}", cpus - 1);
    assert!(errs[0].message.starts_with(&says), "{}", errs[0]);
    let ok = minimal().replace("period_us = 2000", &format!("period_us = 2000\ncore = {}", cpus - 1));
    assert!(config::parse(&ok, MINIMAL).is_ok());
}

/// A control socket in a directory that does not exist is refused (skind creates no directory
/// tree), and checking creates nothing; a relative path is refused too.
#[test]
fn a_control_socket_outside_an_existing_directory_is_refused() {
    let dir = scratch("socket-dir");
    let missing = dir.join("no/such/dir/skind.sock");
    let (text, errs) =
        errors_with("period_us = 2000", &format!("period_us = 2000\ncontrol_socket = \"{}\"", missing.display()));
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!((errs[0].key.as_str(), errs[0].line), ("runtime.control_socket", line_of(&text, "control_socket =")));
    let says = format!("the directory {} does not exist", dir.join("no/such/dir").display());
    assert!(errs[0].message.starts_with(&says), "{}", errs[0]);
    let (_, errs) = errors_with("period_us = 2000", "period_us = 2000\ncontrol_socket = \"skind.sock\"");
    assert!(errs[0].message.contains("must be an absolute path"), "{}", errs[0]);
    let ok = minimal().replace(
        "period_us = 2000",
        &format!("period_us = 2000\ncontrol_socket = \"{}\"", dir.join("s.sock").display()),
    );
    let loaded = config::parse(&ok, MINIMAL);
    let exists = dir.join("no").exists();
    std::fs::remove_dir_all(&dir).ok();
    assert!(loaded.is_ok(), "{loaded:?}");
    assert!(!exists, "checking creates nothing");
}

/// `rtde.host` has no default: left out (key or whole table), it is an error, not 127.0.0.1.
#[test]
fn the_robot_host_is_required() {
    let host_line = minimal().lines().find(|l| l.starts_with("host = ")).unwrap().to_string();
    let (text, errs) = errors_with(&format!("{host_line}\n"), "");
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!((errs[0].key.as_str(), errs[0].line), ("rtde.host", line_of(&text, "[rtde]")), "at its table");
    assert!(errs[0].message.starts_with("required: the robot controller's IP address or host name"), "{}", errs[0]);
    let (_, errs) = errors_with(&format!("[rtde]\n{host_line}\nfrequency = 500.0\n"), "");
    assert_eq!((errs.len(), errs[0].key.as_str(), errs[0].line), (1, "rtde.host", 0), "no [rtde] at all: {errs:?}");
    let (_, errs) = errors_with("host = \"127.0.0.1\"", "host = \"ur5 controller\"");
    assert!(errs[0].message.contains("neither an IP address nor a host name"), "{}", errs[0]);
    for ok in ["192.168.1.102", "ur5-right.lab", "::1"] {
        let text = minimal().replace("host = \"127.0.0.1\"", &format!("host = \"{ok}\""));
        assert_eq!(config::parse(&text, MINIMAL).unwrap().rtde().host, ok);
    }
}

/// More interface boxes than skind serves (64) are refused at the first one too many.
#[test]
fn more_boxes_than_allowed_are_refused() {
    let boxes: String = (2..=66)
        .map(|id| format!("[[skin.box]]\nid = {id}\nlisten = \"127.0.0.1:{}\"\nsource = \"127.0.0.1\"\n\n", 51000 + id))
        .collect();
    let (_, errs) = errors_with("# Cell pose", &format!("{boxes}# Cell pose"));
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert_eq!(errs[0].key, "skin.box[64]");
    assert!(errs[0].message.contains("at most 64 interface boxes"), "{}", errs[0]);
}

/// docs/configuration.md lists every range as the code has it.
#[test]
fn the_documented_ranges_are_the_codes() {
    let doc = std::fs::read_to_string("docs/configuration.md").unwrap();
    for r in config::ranges::ALL {
        let row = format!("| `{}` | {} | {} |", r.key, r.interval(), r.why);
        assert!(doc.contains(&row), "docs/configuration.md lacks the row {row}");
    }
}

/// `skinctl check-config` reports every error in one run: a typo'd key, a wrong type, an unknown
/// key in another table, a negative threshold and an out-of-range gain, each at its own line,
/// in the file's order. Before, the first schema error (the typo) hid all the others.
#[test]
fn every_error_of_a_file_is_reported_at_once() {
    let text = minimal()
        .replace("f_c_th = 0.015", "f_c_thh = 0.015")
        .replace("f_p_th = 0.05", "f_p_th = -0.05")
        .replace("alpha_c = 40.0", "alpha_c = 1e300")
        .replace("alpha_p = 5.0", "alpha_p = \"five\"")
        .replace("period_us = 2000", "period_us = 2000\nperiod_ms = 2");
    let errs = config::parse(&text, MINIMAL).expect_err("five errors").0;
    let found: Vec<(usize, &str)> = errs.iter().map(|e| (e.line, e.key.as_str())).collect();
    let expect = [
        (line_of(&text, "f_c_thh"), "thresholds.f_c_thh"),
        (line_of(&text, "f_p_th = -0.05"), "thresholds.f_p_th"),
        (line_of(&text, "alpha_c = 1e300"), "gains.alpha_c"),
        (line_of(&text, "alpha_p = \"five\""), "gains.alpha_p"),
        (line_of(&text, "period_ms"), "runtime.period_ms"),
    ];
    for e in expect {
        assert!(found.contains(&e), "{e:?} missing from {found:?}");
    }
    assert!(errs.windows(2).all(|w| w[0].line <= w[1].line), "in the file's order: {found:?}");
    let typo = errs.iter().find(|e| e.key == "thresholds.f_c_thh").unwrap();
    assert!(typo.message.contains("unknown field `f_c_thh`"), "{}", typo.message);
    let wrong = errs.iter().find(|e| e.key == "gains.alpha_p").unwrap();
    assert!(wrong.message.contains("expected a number"), "{}", wrong.message);
}
