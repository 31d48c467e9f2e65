//! One table row per fault: median and max over its trials, the aims, met or not.

use crate::trial::{Fault, Spec, Trial};

/// Detection within this long of the cause becoming observable (the aim).
const DETECT_AIM_MS: f64 = 10.0;

pub struct Row {
    cells: Vec<String>,
}

fn median_max(v: &[f64]) -> Option<(f64, f64)> {
    let mut v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let median = if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) };
    Some((median, v[n - 1]))
}

fn fmt_mm(v: &[f64], digits: usize) -> String {
    match median_max(v) {
        Some((m, x)) => format!("{m:.digits$} / {x:.digits$}"),
        None => "-".into(),
    }
}

fn all(trials: &[&Trial], f: impl Fn(&Trial) -> Option<f64>) -> Vec<f64> {
    trials.iter().map(|t| f(t).unwrap_or(f64::NAN)).collect()
}

/// "met" when every trial has the figure and it meets `ok`.
fn verdict(v: &[f64], ok: impl Fn(f64) -> bool) -> &'static str {
    if !v.is_empty() && v.iter().all(|x| x.is_finite() && ok(*x)) { "met" } else { "NOT met" }
}

fn sum(trials: &[&Trial], key: &str) -> f64 {
    trials.iter().map(|t| t.extra.get(key).copied().unwrap_or(0.0)).sum()
}

impl Row {
    pub fn new(spec: &Spec, trials: &[Trial]) -> Row {
        let limits = crate::trial::limits();
        let moved: Vec<&Trial> = trials.iter().filter(|t| t.moving).collect();
        let n = format!("{} of {}", moved.len(), trials.len());
        let reasons: Vec<String> = {
            let mut r: Vec<String> = moved.iter().filter_map(|t| t.reason.clone()).collect();
            r.sort();
            r.dedup();
            r
        };
        let detect = all(&moved, |t| t.detect_ms);
        let zero = all(&moved, |t| t.zero_ms);
        let zero_ok: Vec<f64> =
            moved.iter().map(|t| t.ramp_ms.zip(t.zero_ms).map_or(f64::NAN, |(r, z)| r - z)).collect();
        let ramp = all(&moved, |t| t.ramp_ms);
        let recover = all(&moved, |t| t.recover_ms);
        let follow = all(&moved, |t| t.follow_ms);
        let rest = all(&moved, |t| t.rest_ms);
        let again = all(&moved, |t| t.moving_again_ms);
        let speed = all(&moved, |t| t.robot_speed0);
        let robot = moved.first().map(|t| t.robot.clone()).unwrap_or_default();
        let rise = all(&moved, |t| t.extra.get("robot_speed_rise_in_fault").copied());
        let mut aims = Vec::new();
        match spec.fault {
            Fault::SigKill | Fault::SigStop => {
                let watchdog_aim = limits.stale_after_ms + limits.cycle_ms;
                let watchdog = all(&moved, |t| t.watchdog_after_last_command_ms);
                aims.push(format!(
                    "run watchdog's stop within {watchdog_aim:.0} ms of the last command applied: {} ({} ms, controller time)",
                    verdict(&watchdog, |x| x <= watchdog_aim + 1e-6),
                    fmt_mm(&watchdog, 1),
                ));
                let rest_ok: Vec<f64> = moved
                    .iter()
                    .map(|t| {
                        let allowed = t.robot_speed0.unwrap_or(f64::NAN) / limits.program_accel * 1e3 + limits.cycle_ms;
                        t.rest_after_watchdog_ms.map_or(f64::NAN, |r| allowed - r)
                    })
                    .collect();
                aims.push(format!(
                    "arm at rest |qd| / {} rad/s^2 + one cycle after it: {} ({} ms)",
                    limits.program_accel,
                    verdict(&rest_ok, |x| x >= -1e-6),
                    fmt_mm(&all(&moved, |t| t.rest_after_watchdog_ms), 0),
                ));
            }
            Fault::Flood => {
                let faults = moved.iter().filter(|t| t.reason.is_some()).count();
                let lost = sum(&moved, "box_frames_sent") - sum(&moved, "box_frames_counted");
                let foreign = sum(&moved, "foreign_counted");
                let flood = sum(&moved, "flood_sent");
                let ok = faults == 0 && lost == 0.0 && sum(&moved, "sequence_gaps") == 0.0 && !moved.is_empty();
                aims.push(format!(
                    "no fault, nothing of the box's lost: {} ({faults} faults, {lost:.0} box frames lost of {:.0}, {:.0} kernel drops; \
                     {foreign:.0} foreign frames counted of {flood:.0} sent, {:.0} per s; command at least {:.3} rad/s throughout)",
                    if ok { "met" } else { "NOT met" },
                    sum(&moved, "box_frames_sent"),
                    sum(&moved, "kernel_drops"),
                    median_max(&all(&moved, |t| t.extra.get("flood_per_s").copied())).map_or(0.0, |m| m.0),
                    all(&moved, |t| t.extra.get("min_cmd_speed_during_flood").copied()).into_iter().fold(f64::INFINITY, f64::min),
                ));
            }
            _ => {
                aims.push(format!("detection <= {DETECT_AIM_MS:.0} ms: {}", verdict(&detect, |x| x <= DETECT_AIM_MS)));
                aims.push(format!("zero within the ramp: {}", verdict(&zero_ok, |x| x >= 0.0)));
            }
        }
        let (detect_cell, zero_cell) = match spec.fault {
            Fault::Flood => ("-".to_string(), "-".to_string()),
            Fault::SigKill | Fault::SigStop => (fmt_mm(&detect, 1), "- (no daemon)".to_string()),
            _ => (fmt_mm(&detect, 1), format!("{} (ramp {})", fmt_mm(&zero, 1), fmt_mm(&ramp, 1))),
        };
        let recovery_cell = match spec.fault {
            Fault::Flood => "-".to_string(),
            Fault::SigKill | Fault::SigStop => format!("arm moving again {}", fmt_mm(&again, 0)),
            _ => format!("active {}, command {}", fmt_mm(&recover, 0), fmt_mm(&follow, 0)),
        };
        let mode = match spec.mode {
            skind::skin::SkinMode::Data => "data",
            skind::skin::SkinMode::Event => "event",
        };
        Row {
            cells: vec![
                spec.id.to_string(),
                format!("{} ({mode}; {n} moving at t0)", spec.name),
                format!("{detect_cell} (from {})", spec.observable),
                if reasons.is_empty() { "-".into() } else { reasons.join("; ") },
                zero_cell,
                format!("{recovery_cell} (from {})", spec.recovery_from),
                match median_max(&rise) {
                    Some(_) => format!(
                        "{} rad/s; at rest {} ms; sped up in the fault by {} rad/s; {robot}",
                        fmt_mm(&speed, 3),
                        fmt_mm(&rest, 0),
                        fmt_mm(&rise, 3)
                    ),
                    None => format!("{} rad/s; {robot}", fmt_mm(&speed, 3)),
                },
                aims.join("; "),
            ],
        }
    }
}

pub fn print_table(rows: &[Row]) {
    println!(
        "| # | fault | detection [ms] median / max | detected as | command zero after detection [ms] median / max | recovery [ms] median / max | robot: speed at t0, at rest after t0 [ms], sped up in the fault (from the detection, or the signal, to Active again), what it did (first trial, ms from t0) | aims |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for r in rows {
        println!("| {} |", r.cells.join(" | "));
    }
}
