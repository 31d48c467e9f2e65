//! `skinctl tune`: collect N seconds of per-cell noise with nothing touching the skin, propose
//! baselines and the Alg. 1 thresholds F_c,th / F_p,th (rule: `skind::calibration`), flag broken
//! cells, print a per-cell table, draw the histograms as PNG, and apply only with `--apply`.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use skind::calibration::{FC_SUM, NoiseReport, PROXIMITY, Proposal, Rule, propose};
use skind::control_socket::writeback::{write_baselines, write_event_deltas, write_params};
use skind::control_socket::{CellBaseline, Client, MAX_BASELINES_PER_REQUEST, Request};
use skind::skin::SkinMode;

use super::ctl::SocketArgs;
use crate::sim::plot::{BLACK, BLUE, Canvas, GREY, RED, WHITE};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Seconds of samples to collect (the daemon's clock).
    #[arg(long, default_value_t = 5.0, value_parser = super::ctl::positive_seconds)]
    pub seconds: f64,
    /// Milliseconds between progress polls.
    #[arg(long, default_value_t = 250)]
    pub poll_ms: u64,
    /// Apply the proposal: thresholds and the healthy cells' baselines, through the socket.
    #[arg(long)]
    pub apply: bool,
    /// With --apply: also write them into the --config file and its cell table (comments kept).
    #[arg(long, requires = "apply")]
    pub write_config: bool,
    /// Where the histogram plot goes.
    #[arg(long, default_value = "skinctl-tune.png")]
    pub plot: PathBuf,
    /// Draw no plot.
    #[arg(long)]
    pub no_plot: bool,
    /// Margin added to every cell's force-sum noise [counts].
    #[arg(long, default_value_t = Rule::default().margin_force_counts)]
    pub margin_force: f64,
    /// Margin added to every cell's proximity noise [counts].
    #[arg(long, default_value_t = Rule::default().margin_proximity_counts)]
    pub margin_proximity: f64,
    #[command(flatten)]
    pub socket: SocketArgs,
}

pub fn run(a: Args) -> ExitCode {
    let mut refused = None;
    match tune(&a, &mut refused) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if a.socket.json {
                // A refused apply still shows the proposal it refused.
                println!("{}", serde_json::json!({"ok": false, "error": e, "proposal": refused}));
            }
            eprintln!("skinctl tune: {e}");
            ExitCode::FAILURE
        }
    }
}

/// `refused`: the proposal, when `--apply` refused to apply it (for the JSON error reply).
fn tune(a: &Args, refused: &mut Option<Proposal>) -> Result<(), String> {
    if a.write_config && a.socket.config.is_none() {
        return Err("--write-config needs --config FILE".into());
    }
    let mut c = a.socket.connect()?;
    let now = Current::fetch(&mut c);
    if now.mode == Some(SkinMode::Event) {
        return Err("the skin is in event mode, where an idle cell sends nothing to collect: `skinctl mode data`, \
                    then `skinctl tune`, then `skinctl mode event`"
            .into());
    }
    let report = collect(&mut c, a)?;
    let rule =
        Rule { margin_force_counts: a.margin_force, margin_proximity_counts: a.margin_proximity, ..Rule::default() };
    let scales = scales(a.socket.config.as_deref());
    let proposal = propose(&report, &rule, |id| scales.get(&id).copied().unwrap_or([1.0; 4]));
    let plot = if a.no_plot {
        None
    } else {
        draw(&report, &proposal, &a.plot)?;
        Some(a.plot.clone())
    };
    let applied = match a.apply.then(|| apply(&mut c, a, &proposal)).transpose() {
        Ok(applied) => applied,
        Err(e) => {
            // What was refused, and why the collection was not of an idle skin.
            if !a.socket.json {
                print!("{}", table(&report, &proposal, &now));
            }
            *refused = Some(proposal);
            return Err(e);
        }
    };
    if a.socket.json {
        let out = serde_json::json!({
            "ok": true,
            "elapsed_s": report.elapsed_s,
            "proposal": proposal,
            "applied": applied.is_some(),
            "params_version": applied.as_ref().map(|x| x.0),
            "current": {
                "f_c_th": now.f_c_th,
                "f_p_th": now.f_p_th,
                "event_delta_force": now.delta_force,
                "event_delta_proximity": now.delta_proximity,
            },
            "plot": plot,
        });
        println!("{}", serde_json::to_string_pretty(&out).unwrap_or_default());
    } else {
        print!("{}", table(&report, &proposal, &now));
        if let Some(p) = &plot {
            println!(
                "plot       {} (top: force-sum noise above baseline, all healthy cells; middle: proximity; bottom: \
                 each cell's force noise, broken cells red; red lines: proposed thresholds)",
                p.display()
            );
        }
        match &applied {
            Some((v, notes)) => {
                println!("applied    thresholds as parameter version {v}");
                for n in notes {
                    println!("           {n}");
                }
            }
            None => println!("nothing changed (run with --apply to apply the proposal)"),
        }
    }
    Ok(())
}

/// What the daemon runs with now, shown beside the proposal; `None` where the daemon did not say.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Current {
    pub f_c_th: Option<f64>,
    pub f_p_th: Option<f64>,
    pub delta_force: Option<u16>,
    pub delta_proximity: Option<u16>,
    pub mode: Option<SkinMode>,
}

impl Current {
    fn fetch(c: &mut Client) -> Self {
        let params = c.call(&Request::GetParams).ok().and_then(|r| r.params);
        let status = c.call(&Request::Status).ok().and_then(|r| r.status);
        let setup = status.as_ref().and_then(|s| s.boxes.first()).map(|b| b.setup);
        Self {
            f_c_th: params.as_ref().and_then(|p| p.get("f_c_th")),
            f_p_th: params.as_ref().and_then(|p| p.get("f_p_th")),
            delta_force: setup.map(|u| u.event_delta_force),
            delta_proximity: setup.map(|u| u.event_delta_proximity),
            mode: status.map(|s| s.mode),
        }
    }
}

/// A proposal this many times below the value in force or less makes the skin "much more
/// sensitive": the table warns.
pub const MUCH_MORE_SENSITIVE: f64 = 0.5;

/// `  f_c_th              0.050000     0.001900     0.04x   (26x more sensitive: ...)`.
fn compare_line(s: &mut String, key: &str, current: Option<f64>, proposed: Option<f64>, unit: &str) {
    let show = |v: Option<f64>| {
        v.map_or("-".to_string(), |v| if unit.is_empty() { format!("{v:.6}") } else { format!("{v:.0}") })
    };
    let factor = current.zip(proposed).filter(|(c, _)| *c > 0.0).map(|(c, p)| p / c);
    let (factor_text, note) = match factor {
        Some(f) if f <= MUCH_MORE_SENSITIVE && f > 0.0 => (
            format!("{f:.2}x"),
            format!(
                "   WARNING: {:.0}x more sensitive than now: look for noisy or touched cells before --apply",
                1.0 / f
            ),
        ),
        Some(f) => (format!("{f:.2}x"), String::new()),
        None => ("-".to_string(), String::new()),
    };
    let _ = writeln!(s, "  {key:<22} {:>12} {:>12} {:>8}{note}", show(current), show(proposed), factor_text);
}

/// Starts a collection, shows progress until `seconds` of samples are in, stops it and fetches
/// the statistics with histograms.
fn collect(c: &mut Client, a: &Args) -> Result<NoiseReport, String> {
    c.call(&Request::NoiseStart).map_err(|e| e.to_string())?;
    let wall_limit = Duration::from_secs_f64(a.seconds * 3.0 + 10.0);
    let start = Instant::now();
    let poll = Duration::from_millis(a.poll_ms.max(1));
    let result = (|| loop {
        std::thread::sleep(poll);
        let r = c.call(&Request::NoiseFetch { histograms: false }).map_err(|e| e.to_string())?;
        let n = r.noise.ok_or("noise_fetch reply without statistics")?;
        progress(&n, a.seconds);
        if n.elapsed_s >= a.seconds {
            return Ok(());
        }
        if start.elapsed() > wall_limit {
            return Err(format!(
                "only {:.1} s of samples after {:.0} s: is the skin in data mode?",
                n.elapsed_s,
                start.elapsed().as_secs_f64()
            ));
        }
    })();
    eprintln!();
    let stopped = c.call(&Request::NoiseStop).map_err(|e| e.to_string());
    result?;
    stopped?;
    let r = c.call(&Request::NoiseFetch { histograms: true }).map_err(|e| e.to_string())?;
    r.noise.ok_or_else(|| "noise_fetch reply without statistics".to_string())
}

fn progress(n: &NoiseReport, seconds: f64) {
    let frac = (n.elapsed_s / seconds).clamp(0.0, 1.0);
    let bar: String = (0..30).map(|i| if (i as f64) < frac * 30.0 { '#' } else { '.' }).collect();
    let samples = n.cells.iter().map(|c| c.channels.first().map_or(0, |ch| ch.n));
    let (min, max) = samples.fold((u64::MAX, 0), |(lo, hi), s| (lo.min(s), hi.max(s)));
    let min = if n.cells.is_empty() { 0 } else { min };
    let mut e = std::io::stderr().lock();
    let _ = write!(
        e,
        "\rcollecting {:5.1} / {:.1} s [{bar}] {} cells, {min}-{max} samples per cell ",
        n.elapsed_s,
        seconds,
        n.cells.len()
    );
    let _ = e.flush();
}

/// Per-cell channel scales from the config's cell table (1 when there is no config or it does not
/// load).
fn scales(cfg: Option<&Path>) -> HashMap<u16, [f64; 4]> {
    let Some(path) = cfg else { return HashMap::new() };
    match skind::config::load(path) {
        Ok(c) => c.skin().cells.iter().map(|c| (c.id, c.scale)).collect(),
        Err(e) => {
            eprintln!("skinctl tune: {}: not loaded, scales taken as 1:\n{e}", path.display());
            HashMap::new()
        }
    }
}

/// Thresholds and baselines through the socket (and into the files with --write-config).
fn apply(c: &mut Client, a: &Args, p: &Proposal) -> Result<(u64, Vec<String>), String> {
    let (Some(f_c_th), Some(f_p_th)) = (p.f_c_th, p.f_p_th) else {
        return Err("no healthy cell: nothing to apply".into());
    };
    // A touched cell means the collection was not of an idle skin: its neighbours' readings may
    // carry the touch too (below the flag's 5 %), so nothing is applied.
    let touched: Vec<String> = p
        .cells
        .iter()
        .filter(|c| c.flags.iter().any(|f| matches!(f, skind::calibration::CellFlag::Touched { .. })))
        .map(|c| c.id.to_string())
        .collect();
    if !touched.is_empty() {
        return Err(format!(
            "cell(s) {} touched during the collection: nothing applied; collect again with nothing touching the skin",
            touched.join(", ")
        ));
    }
    // Baselines first, thresholds only once every baseline was accepted: the proposed thresholds
    // sit just above the noise around the NEW baselines, so with the old baselines still in force
    // an idle cell's offset would count as contact (phantom touches).
    let healthy: Vec<CellBaseline> =
        p.cells.iter().filter(|c| !c.is_broken()).map(|c| CellBaseline { id: c.id, baseline: c.baseline }).collect();
    let mut accepted = 0;
    for chunk in healthy.chunks(MAX_BASELINES_PER_REQUEST) {
        c.call(&Request::SetBaselines { cells: chunk.to_vec() }).map_err(|e| {
            format!(
                "baselines: {e}; the thresholds were NOT changed (new baselines for the first {accepted} of {} \
                 healthy cells, the rest keep theirs); run tune --apply again",
                healthy.len()
            )
        })?;
        accepted += chunk.len();
    }
    let values = [("f_c_th".to_string(), f_c_th), ("f_p_th".to_string(), f_p_th)].into();
    let reply = c.call(&Request::SetParams { values }).map_err(|e| {
        format!("thresholds: {e} (the new baselines of all {} healthy cells are in force)", healthy.len())
    })?;
    let version = reply.version.unwrap_or(0);
    let mut notes = vec![format!("baselines of {} healthy cells (broken cells kept theirs)", healthy.len())];
    let deltas = p.event_delta_force.zip(p.event_delta_proximity);
    if let Some((force, proximity)) = deltas {
        let reply =
            c.call(&Request::SetEventDeltas { force, proximity }).map_err(|e| format!("event thresholds: {e}"))?;
        notes.extend(reply.message);
    }
    if let (true, Some(cfg)) = (a.write_config, &a.socket.config) {
        if let Some((force, proximity)) = deltas {
            write_event_deltas(cfg, force, proximity)?;
            notes.push(format!("event thresholds written to {}", cfg.display()));
        }
        if let Some(params) = &reply.params {
            write_params(cfg, params)?;
            notes.push(format!("thresholds written to {}", cfg.display()));
        }
        let (file, missing) = write_baselines(cfg, &healthy)?;
        notes.push(format!("baselines written to {}", file.display()));
        if !missing.is_empty() {
            notes.push(format!("cells not in the table: {missing:?}"));
        }
    }
    Ok((version, notes))
}

/// The per-cell table and the proposal beside what is in force now, as printed.
pub fn table(r: &NoiseReport, p: &Proposal, now: &Current) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "{:.1} s of samples from {} cells", r.elapsed_s, r.cells.len());
    let _ = writeln!(
        s,
        "{:>5} {:>7} {:>23} {:>7} {:>8} {:>9} {:>7} {:>8}  flags",
        "cell", "samples", "force mean 1/2/3", "sd max", "Fc noise", "prox mean", "prox sd", "Fp noise"
    );
    for (c, cp) in r.cells.iter().zip(&p.cells) {
        let ch = &c.channels;
        let (means, sd) = if ch.len() > FC_SUM {
            let sd = ch[..3].iter().map(|x| x.variance.sqrt()).fold(0.0, f64::max);
            (format!("{:.1}/{:.1}/{:.1}", ch[0].mean, ch[1].mean, ch[2].mean), sd)
        } else {
            ("-".into(), 0.0)
        };
        let (pm, psd) = ch.get(PROXIMITY).map_or((0.0, 0.0), |x| (x.mean, x.variance.sqrt()));
        let flags: Vec<String> = cp.flags.iter().map(ToString::to_string).collect();
        let _ = writeln!(
            s,
            "{:>5} {:>7} {:>23} {:>7.2} {:>8.2} {:>9.1} {:>7.1} {:>8.1}  {}",
            cp.id,
            cp.samples,
            means,
            sd,
            cp.force_noise,
            pm,
            psd,
            cp.proximity_noise,
            if flags.is_empty() { "ok".to_string() } else { flags.join(", ") }
        );
    }
    let broken: Vec<String> = p.broken().map(|c| c.id.to_string()).collect();
    let _ = writeln!(s, "(counts; noise = P95 - mean of the force sum / proximity, times the cell's scale)");
    let _ = writeln!(
        s,
        "broken     {}",
        if broken.is_empty() { "none".to_string() } else { format!("{} cell(s): {}", broken.len(), broken.join(", ")) }
    );
    let fmt = |v: Option<f64>, fs: f64| {
        v.map_or("- (no healthy cell)".to_string(), |v| format!("{v:.6} ({:.1} counts)", v * fs))
    };
    let _ =
        writeln!(s, "proposed   f_c_th = {}   (margin {} counts)", fmt(p.f_c_th, 1024.0), p.rule.margin_force_counts);
    let _ = writeln!(
        s,
        "proposed   f_p_th = {}   (margin {} counts)",
        fmt(p.f_p_th, 65536.0),
        p.rule.margin_proximity_counts
    );
    let delta = |v: Option<u16>| v.map_or("- (no healthy cell)".to_string(), |v| format!("{v} counts"));
    let _ = writeln!(
        s,
        "proposed   event_delta_force = {}, event_delta_proximity = {}   (an idle cell's largest swing: no event when idle)",
        delta(p.event_delta_force),
        delta(p.event_delta_proximity)
    );
    let _ = writeln!(s, "  {:<22} {:>12} {:>12} {:>8}", "", "current", "proposed", "factor");
    compare_line(&mut s, "f_c_th", now.f_c_th, p.f_c_th, "");
    compare_line(&mut s, "f_p_th", now.f_p_th, p.f_p_th, "");
    let counts = |v: Option<u16>| v.map(f64::from);
    compare_line(&mut s, "event_delta_force", counts(now.delta_force), counts(p.event_delta_force), "counts");
    compare_line(
        &mut s,
        "event_delta_proximity",
        counts(now.delta_proximity),
        counts(p.event_delta_proximity),
        "counts",
    );
    if let (Some(d), Some(f_c_th)) = (p.event_delta_force, p.f_c_th) {
        if f64::from(d) >= f_c_th * 1024.0 {
            let _ = writeln!(
                s,
                "warning    the force swing ({d} counts) is not below f_c_th ({:.1} counts): a light touch may send no \
                 force event; look for noisy cells above",
                f_c_th * 1024.0
            );
        }
    }
    s
}

/// Aggregated noise histograms of the healthy cells (deviation from each cell's mean), the
/// thresholds, and a per-cell strip.
pub fn draw(r: &NoiseReport, p: &Proposal, path: &Path) -> Result<(), String> {
    const W: u32 = 900;
    const H: u32 = 640;
    const X0: i64 = 80;
    const PW: i64 = 768;
    let mut c = Canvas::new(W, H, WHITE);
    c.text(X0, 8, "SKINCTL TUNE: NOISE ABOVE BASELINE, HEALTHY CELLS", 2, BLACK);
    // (channel, first deviation shown, counts per column, columns, threshold counts, label)
    let panels = [
        (FC_SUM, -16i64, 1i64, 64i64, p.f_c_th.map(|t| t * 1024.0), "FORCE SUM (COUNTS, SQRT HEIGHT)", 40i64),
        (PROXIMITY, -512, 16, 128, p.f_p_th.map(|t| t * 65536.0), "PROXIMITY (COUNTS, SQRT HEIGHT)", 300),
    ];
    for (ch, lo, step, cols, th, label, top) in panels {
        let height = 200i64;
        let mut bins = vec![0u64; cols as usize];
        for (cell, cp) in r.cells.iter().zip(&p.cells) {
            let (Some(stats), false) = (cell.channels.get(ch), cp.is_broken()) else { continue };
            let Some(h) = &stats.histogram else { continue };
            for (b, &n) in h.bins.iter().enumerate() {
                let centre = (h.origin + b as i64 * i64::from(h.width)) as f64 + (f64::from(h.width) - 1.0) / 2.0;
                let col = ((centre - stats.mean - lo as f64) / step as f64).floor() as i64;
                if n > 0 && (0..cols).contains(&col) {
                    bins[col as usize] += u64::from(n);
                }
            }
        }
        let max = bins.iter().copied().max().unwrap_or(0).max(1) as f64;
        let cw = PW / cols;
        let y1 = top + height;
        c.text(X0, top - 14, label, 2, BLACK);
        // Grid: every 8 columns, with its deviation value.
        for g in (0..=cols).step_by(8) {
            let x = X0 + g * cw;
            c.rect(x, top, x + 1, y1, GREY);
            c.text(x - 6, y1 + 6, &(lo + g * step).to_string(), 1, BLACK);
        }
        // Bars, sqrt-scaled so the tail stays visible.
        for (i, &n) in bins.iter().enumerate() {
            let hgt = ((n as f64 / max).sqrt() * height as f64).round() as i64;
            let x = X0 + i as i64 * cw;
            c.rect(x + 1, y1 - hgt, x + cw, y1, BLUE);
        }
        c.rect(X0, y1, X0 + PW, y1 + 1, BLACK);
        let zero = X0 + (-lo / step) * cw;
        c.rect(zero, top, zero + 1, y1, BLACK);
        if let Some(t) = th {
            let x = X0 + ((t - lo as f64) / step as f64 * cw as f64).round() as i64;
            c.rect(x - 1, top, x + 2, y1, RED);
            c.text(x + 4, top + 4, &format!("TH {t:.1}"), 2, RED);
        }
    }
    // Per-cell strip: force noise per cell; broken cells full height in red.
    let (top, height) = (560i64, 60i64);
    c.text(X0, top - 14, "PER CELL FORCE NOISE, BROKEN = RED", 2, BLACK);
    let n = p.cells.len().max(1) as i64;
    let maxn = p.cells.iter().filter(|c| !c.is_broken()).map(|c| c.force_noise).fold(1.0, f64::max);
    for (i, cp) in p.cells.iter().enumerate() {
        let x0 = X0 + i as i64 * PW / n;
        let x1 = (X0 + (i as i64 + 1) * PW / n).max(x0 + 1);
        if cp.is_broken() {
            c.rect(x0, top, x1, top + height, RED);
        } else {
            let hgt = ((cp.force_noise / maxn) * height as f64).round() as i64;
            c.rect(x0, top + height - hgt, x1, top + height, BLUE);
        }
    }
    c.write_png(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn proposal(f_c_th: f64, f_p_th: f64, force: u16, proximity: u16) -> Proposal {
        Proposal {
            f_c_th: Some(f_c_th),
            f_p_th: Some(f_p_th),
            event_delta_force: Some(force),
            event_delta_proximity: Some(proximity),
            rule: Rule::default(),
            cells: Vec::new(),
        }
    }

    fn report() -> NoiseReport {
        NoiseReport { collecting: false, elapsed_s: 5.0, ignored: 0, cells: Vec::new() }
    }

    /// Every key is shown with the value in force, the proposal and their ratio; a proposal
    /// much below today's value (25x more sensitive) is called out.
    #[test]
    fn the_table_shows_current_proposed_and_the_factor_and_warns_when_much_more_sensitive() {
        let now = Current {
            f_c_th: Some(0.05),
            f_p_th: Some(0.05),
            delta_force: Some(5),
            delta_proximity: Some(96),
            mode: Some(SkinMode::Data),
        };
        let t = table(&report(), &proposal(0.002, 0.04, 4, 120), &now);
        let line =
            |key: &str| t.lines().find(|l| l.trim_start().starts_with(key)).unwrap_or_else(|| panic!("{key}:\n{t}"));
        let fc = line("f_c_th ");
        assert!(fc.contains("0.050000") && fc.contains("0.002000") && fc.contains("0.04x"), "{fc}");
        assert!(fc.contains("WARNING: 25x more sensitive"), "{fc}");
        let fp = line("f_p_th ");
        assert!(
            fp.contains("0.050000") && fp.contains("0.040000") && fp.contains("0.80x") && !fp.contains("WARNING"),
            "{fp}"
        );
        let df = line("event_delta_force ");
        assert!(df.contains(" 5 ") && df.contains(" 4 ") && df.contains("0.80x"), "{df}");
        let dp = line("event_delta_proximity ");
        assert!(dp.contains("96") && dp.contains("120") && dp.contains("1.25x"), "{dp}");
        // Without the daemon's values the proposal is still shown, without a factor.
        let t = table(&report(), &proposal(0.002, 0.04, 4, 120), &Current::default());
        assert!(t.lines().any(|l| l.trim_start().starts_with("f_c_th") && l.contains("0.002000")), "{t}");
    }
}
