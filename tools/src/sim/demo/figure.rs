//! The demo's plot, laid out like the first paper's Fig. 7: per mode (columns: data, event) the
//! forces of the most pressed cell (Fig. 7c: the fused F_z and Alg. 1's two terms, contact
//! alpha_c F_c and proximity alpha_p F_p), the skin torques tau_skin and the commanded joint
//! velocities over time (rows), with the scenario's phases marked. Rows share their y range so
//! the two modes compare at a glance.

use std::path::Path;

use crate::sim::plot::{BLACK, BLUE, Canvas, DARK_GREY, GREY, JOINTS, RED, Rgb, WHITE};
use crate::sim::skinsim::Scenario;
use skind::skin::SkinMode;

use super::session::{ModeRun, TracePoint};

const W: i64 = 1600;
const H: i64 = 1140;
const LEFT: i64 = 110;
const RIGHT: i64 = 30;
const GAP_X: i64 = 110;
const TOP: i64 = 110;
const ROW_H: i64 = 250;
const GAP_Y: i64 = 90;
const FONT: i64 = 2;

struct Row {
    title: &'static str,
    unit: &'static str,
    series: fn(&TracePoint, usize) -> f64,
    count: usize,
    /// Colour of each series (the joints' colours for per-joint rows).
    colours: &'static [Rgb],
}

/// Row 1's series: F_z, then its contact and proximity terms.
const FORCE_COLOURS: [Rgb; 3] = [BLACK, RED, BLUE];

const ROWS: [Row; 3] = [
    Row {
        title: "MOST PRESSED CELL: F_Z, CONTACT, PROXIMITY",
        unit: "N",
        series: |p, j| match j {
            0 => p.sample.fz_max,
            k => p.sample.fz_terms[k - 1],
        },
        count: 3,
        colours: &FORCE_COLOURS,
    },
    Row { title: "SKIN TORQUES TAU_SKIN", unit: "NM", series: |p, j| p.sample.tau_skin[j], count: 6, colours: &JOINTS },
    Row {
        title: "COMMANDED JOINT VELOCITIES QD",
        unit: "RAD/S",
        series: |p, j| p.sample.qd_cmd[j],
        count: 6,
        colours: &JOINTS,
    },
];

/// A "nice" tick step for `range` with about `n` ticks (1, 2 or 5 times a power of ten).
pub fn nice_step(range: f64, n: f64) -> f64 {
    if !(range.is_finite() && range > 0.0) {
        return 1.0;
    }
    let raw = range / n;
    let p = 10f64.powf(raw.log10().floor());
    let m = raw / p;
    p * if m < 1.5 {
        1.0
    } else if m < 3.5 {
        2.0
    } else if m < 7.5 {
        5.0
    } else {
        10.0
    }
}

fn label(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 { 0 } else { (-step.log10().floor()) as usize };
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') { "0".into() } else { s }
}

/// Draws the figure for `runs` (one column each) and writes it to `path`.
pub fn draw(runs: &[ModeRun], scenario: &Scenario, path: &Path) -> Result<(), String> {
    let mut c = Canvas::new(W as u32, H as u32, WHITE);
    let cols = runs.len().max(1) as i64;
    let pw = (W - LEFT - RIGHT - GAP_X * (cols - 1)) / cols;
    let t_end = runs.iter().map(|r| r.scenario_s).fold(0.0f64, f64::max).max(1.0);
    let title = format!("SKIND DEMO: {} SCENARIO, DAEMON IN DATA AND EVENT MODE (CF. FIG. 7)", scenario.name);
    c.text((W - Canvas::text_width(&title, 3)) / 2, 18, &title, 3, BLACK);

    for (r, row) in ROWS.iter().enumerate() {
        // Shared y range of this row over both modes.
        let (mut lo, mut hi) = (0.0f64, 0.0f64);
        for run in runs {
            for p in &run.trace {
                for j in 0..row.count {
                    let v = (row.series)(p, j);
                    if v.is_finite() {
                        lo = lo.min(v);
                        hi = hi.max(v);
                    }
                }
            }
        }
        if hi - lo < 1e-9 {
            hi = lo + 1.0;
        }
        let step = nice_step(hi - lo, 4.0);
        let (lo, hi) = ((lo / step).floor() * step, (hi / step).ceil() * step);
        let y0 = TOP + r as i64 * (ROW_H + GAP_Y);
        for (k, run) in runs.iter().enumerate() {
            let x0 = LEFT + k as i64 * (pw + GAP_X);
            let mode = match run.mode {
                SkinMode::Data => "DATA MODE",
                SkinMode::Event => "EVENT MODE",
            };
            c.text(x0, y0 - 44, &format!("{mode}: {} [{}]", row.title, row.unit), FONT, BLACK);
            let px = |t: f64| x0 + ((t / t_end) * pw as f64).round() as i64;
            let py = |v: f64| y0 + ROW_H - (((v - lo) / (hi - lo)) * ROW_H as f64).round() as i64;
            // Phase bands and names.
            for (i, ph) in scenario.phases.iter().enumerate() {
                if ph.start > t_end {
                    continue;
                }
                let (a, b) = (px(ph.start), px(ph.end.min(t_end)));
                if i % 2 == 1 {
                    c.rect(a, y0, b, y0 + ROW_H, [244, 244, 248]);
                }
                c.line(a, y0, a, y0 + ROW_H, 1, GREY);
                let w = Canvas::text_width(&ph.name, FONT);
                c.text((a + b - w) / 2, y0 - 16, &ph.name, FONT, DARK_GREY);
            }
            // Y grid and labels.
            let mut v = lo;
            while v <= hi + step * 0.5 {
                let y = py(v);
                c.line(x0, y, x0 + pw, y, 1, if v.abs() < step * 1e-6 { DARK_GREY } else { GREY });
                let s = label(v, step);
                c.text(x0 - 10 - Canvas::text_width(&s, FONT), y - 5, &s, FONT, BLACK);
                v += step;
            }
            // X ticks every second, labelled every two.
            let mut t = 0.0;
            while t <= t_end + 1e-9 {
                let x = px(t);
                c.line(x, y0 + ROW_H, x, y0 + ROW_H + 5, 1, BLACK);
                if (t as i64) % 2 == 0 {
                    let s = format!("{t:.0}");
                    c.text(x - Canvas::text_width(&s, FONT) / 2, y0 + ROW_H + 10, &s, FONT, BLACK);
                }
                t += 1.0;
            }
            if r == ROWS.len() - 1 {
                let s = "TIME (S)";
                c.text(x0 + (pw - Canvas::text_width(s, FONT)) / 2, y0 + ROW_H + 32, s, FONT, BLACK);
            }
            // Series.
            for j in 0..row.count {
                let colour: Rgb = row.colours[j];
                let mut prev: Option<(i64, i64)> = None;
                for p in &run.trace {
                    let v = (row.series)(p, j);
                    if !v.is_finite() {
                        prev = None;
                        continue;
                    }
                    let pt = (px(p.t_s), py(v));
                    if let Some(q) = prev
                        && q != pt
                    {
                        c.line(q.0, q.1, pt.0, pt.1, 2, colour);
                    }
                    prev = Some(pt);
                }
            }
            // Frame.
            c.line(x0, y0, x0 + pw, y0, 1, BLACK);
            c.line(x0, y0 + ROW_H, x0 + pw, y0 + ROW_H, 1, BLACK);
            c.line(x0, y0, x0, y0 + ROW_H, 1, BLACK);
            c.line(x0 + pw, y0, x0 + pw, y0 + ROW_H, 1, BLACK);
        }
    }
    // Joint legend.
    let y = H - 40;
    let mut x = LEFT;
    c.text(x, y, "JOINTS:", FONT, BLACK);
    x += Canvas::text_width("JOINTS: ", FONT) + 10;
    for (j, colour) in JOINTS.iter().enumerate() {
        c.rect(x, y + 3, x + 30, y + 7, *colour);
        let s = format!("{}", j + 1);
        c.text(x + 36, y, &s, FONT, BLACK);
        x += 70;
    }
    // Force legend (row 1, Fig. 7c).
    x += 40;
    for (name, colour) in ["F_Z", "CONTACT A_C F_C", "PROXIMITY A_P F_P"].iter().zip(FORCE_COLOURS) {
        c.rect(x, y + 3, x + 30, y + 7, colour);
        c.text(x + 36, y, name, FONT, BLACK);
        x += 46 + Canvas::text_width(name, FONT);
    }
    let note = "I-VI: THE SCENARIO'S PHASES (TABLE I)";
    c.text(W - RIGHT - Canvas::text_width(note, FONT), y, note, FONT, DARK_GREY);
    c.write_png(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_steps_and_labels() {
        assert_eq!(nice_step(10.0, 4.0), 2.0);
        assert_eq!(nice_step(0.3, 4.0), 0.1);
        assert_eq!(nice_step(16.0, 4.0), 5.0);
        assert_eq!(label(-0.0000001, 0.1), "0");
        assert_eq!(label(0.2, 0.1), "0.2");
        assert_eq!(label(15.0, 5.0), "15");
    }
}
