//! `skinctl torque`: the skin torque of JSON-lines stimuli, offline, with the first paper's
//! controllers. A user can check a calibration with it; tests and benchmarks use it too.
//!
//! Input, one JSON object per line: `{"q":[6 numbers],"cells":[{"id":N,"fc":x,"fp":y},...]}`
//! with F_c and F_p already normalised. A line is the complete skin state: cells it does not
//! list have F_c = F_p = 0. Alg. 1 is applied with the config's thresholds and gains.
//!
//! Output, one line per well-formed input line: `{"tau":[6 numbers]}` [N m].
//!
//! `--mode data`: every cell is a sample (Alg. 3), then `update(q)` (Alg. 4).
//! `--mode event`: only the channels that changed since the previous line reach the controller,
//! as force / proximity events (Alg. 5), then `update(q)` (Alg. 6, with q_e,th).
//!
//! A malformed line (bad JSON, wrong q length, unknown or repeated cell id) is reported on
//! stderr as `line N: ...`, produces no output line and the run goes on; the exit status is 1
//! when any line was malformed.

use std::io::{self, BufRead, Write};
use std::process::ExitCode;

use serde::Deserialize;
use skind::config::Config;
use skind::control::torque::{Algorithm, CellEvent, DataController, EventController, TorqueStats};
use skind::model::DOF;
use skind::skin::CellIndex;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum AlgorithmArg {
    /// Algorithm 2: explicit per-cell Jacobian.
    Cellwise,
    /// Eq. 11-20: component-wise.
    #[default]
    Componentwise,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum ModeArg {
    /// Algorithms 3 and 4.
    #[default]
    Data,
    /// Algorithms 5 and 6.
    Event,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Configuration file (robot, cell table, thresholds, gains).
    #[arg(long)]
    pub config: std::path::PathBuf,
    /// Per-cell torque computation.
    #[arg(long, value_enum, default_value_t)]
    pub algorithm: AlgorithmArg,
    /// Controller: data mode (Alg. 3-4) or event mode (Alg. 5-6).
    #[arg(long, value_enum, default_value_t)]
    pub mode: ModeArg,
    /// Print the controller's counters on stderr at the end.
    #[arg(long)]
    pub stats: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Line {
    q: [f64; DOF],
    #[serde(default)]
    cells: Vec<CellIn>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CellIn {
    id: u16,
    #[serde(default)]
    fc: f64,
    #[serde(default)]
    fp: f64,
}

enum Controller {
    Data(DataController),
    Event(EventController),
}

/// The state of one run: a controller, the id map and the previous line's skin state.
pub struct Runner {
    controller: Controller,
    index: CellIndex,
    current: Vec<(f64, f64)>,
    previous: Vec<(f64, f64)>,
    seen: Vec<bool>,
}

/// What a run did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Summary {
    pub lines: u64,
    pub malformed: u64,
    pub stats: TorqueStats,
}

impl Runner {
    pub fn new(config: &Config, algorithm: AlgorithmArg, mode: ModeArg) -> Result<Self, String> {
        let alg = match algorithm {
            AlgorithmArg::Cellwise => Algorithm::CellWise,
            AlgorithmArg::Componentwise => Algorithm::ComponentWise,
        };
        let controller = match mode {
            ModeArg::Data => Controller::Data(DataController::new(
                config.robot(),
                &config.skin().cells,
                &config.thresholds(),
                &config.gains(),
                alg,
            )),
            ModeArg::Event => Controller::Event(EventController::new(
                config.robot(),
                &config.skin().cells,
                &config.thresholds(),
                &config.gains(),
                alg,
            )),
        };
        let index = CellIndex::new(&config.skin().cells).map_err(|e| e.to_string())?;
        let n = config.skin().cells.len();
        Ok(Self {
            controller,
            index,
            current: vec![(0.0, 0.0); n],
            previous: vec![(0.0, 0.0); n],
            seen: vec![false; n],
        })
    }

    /// One input line -> tau, or the reason it is malformed.
    pub fn line(&mut self, text: &str) -> Result<[f64; DOF], String> {
        let line: Line = serde_json::from_str(text).map_err(|e| e.to_string())?;
        if !line.q.iter().all(|v| v.is_finite()) {
            return Err("q has a non-finite entry".into());
        }
        self.current.iter_mut().for_each(|c| *c = (0.0, 0.0));
        self.seen.iter_mut().for_each(|s| *s = false);
        for c in &line.cells {
            let i = self.index.get(c.id).ok_or_else(|| format!("unknown cell id {}", c.id))?;
            if std::mem::replace(&mut self.seen[i], true) {
                return Err(format!("cell id {} listed twice", c.id));
            }
            self.current[i] = (c.fc, c.fp);
        }
        let tau = match &mut self.controller {
            Controller::Data(d) => {
                for (i, &(fc, fp)) in self.current.iter().enumerate() {
                    d.on_sample(i, fc, fp); // Alg. 3
                }
                d.update(&line.q) // Alg. 4
            }
            Controller::Event(e) => {
                for (i, (&(fc, fp), prev)) in self.current.iter().zip(&self.previous).enumerate() {
                    if fc != prev.0 {
                        e.on_event(i, CellEvent::Force(fc)); // Alg. 5
                    }
                    if fp != prev.1 {
                        e.on_event(i, CellEvent::Proximity(fp));
                    }
                }
                e.update(&line.q) // Alg. 6
            }
        };
        self.previous.copy_from_slice(&self.current);
        Ok(tau)
    }

    pub fn stats(&self) -> TorqueStats {
        match &self.controller {
            Controller::Data(d) => d.stats(),
            Controller::Event(e) => e.stats(),
        }
    }

    /// Runs over all lines of `input`; blank lines are skipped.
    pub fn process(&mut self, input: impl BufRead, mut out: impl Write, mut err: impl Write) -> io::Result<Summary> {
        let mut summary = Summary::default();
        for (n, text) in input.lines().enumerate() {
            let text = text?;
            if text.trim().is_empty() {
                continue;
            }
            summary.lines += 1;
            match self.line(&text) {
                Ok(tau) => {
                    serde_json::to_writer(&mut out, &serde_json::json!({ "tau": tau }))?;
                    out.write_all(b"\n")?;
                }
                Err(e) => {
                    summary.malformed += 1;
                    writeln!(err, "line {}: {e}", n + 1)?;
                }
            }
        }
        out.flush()?;
        summary.stats = self.stats();
        Ok(summary)
    }
}

pub fn run(args: Args) -> ExitCode {
    let config = match skind::config::load(&args.config) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    let mut runner = match Runner::new(&config, args.algorithm, args.mode) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("skinctl torque: {e}");
            return ExitCode::from(2);
        }
    };
    let (stdin, stdout, stderr) = (io::stdin(), io::stdout(), io::stderr());
    match runner.process(stdin.lock(), io::BufWriter::new(stdout.lock()), stderr.lock()) {
        Ok(s) => {
            if args.stats {
                eprintln!("{} lines, {} malformed; {:?}", s.lines, s.malformed, s.stats);
            }
            if s.malformed > 0 { ExitCode::from(1) } else { ExitCode::SUCCESS }
        }
        Err(e) => {
            eprintln!("skinctl torque: {e}");
            ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> Config {
        skind::config::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/minimal.toml")).unwrap()
    }

    fn run_text(cfg: &Config, alg: AlgorithmArg, mode: ModeArg, input: &str) -> (Vec<[f64; DOF]>, String, Summary) {
        let mut r = Runner::new(cfg, alg, mode).unwrap();
        let (mut out, mut err) = (Vec::new(), Vec::new());
        let s = r.process(input.as_bytes(), &mut out, &mut err).unwrap();
        let taus = String::from_utf8(out)
            .unwrap()
            .lines()
            .map(|l| {
                let v: serde_json::Value = serde_json::from_str(l).unwrap();
                let t: Vec<f64> = serde_json::from_value(v["tau"].clone()).unwrap();
                t.try_into().unwrap()
            })
            .collect();
        (taus, String::from_utf8(err).unwrap(), s)
    }

    const INPUT: &str = r#"{"q":[0,-1,1,0,0.5,0],"cells":[]}
{"q":[0,-1,1,0,0.5,0],"cells":[{"id":1,"fc":0.5,"fp":0.0},{"id":3,"fc":0.2,"fp":0.3}]}
{"q":[0.01,-1,1,0,0.5,0],"cells":[{"id":1,"fc":0.5,"fp":0.0},{"id":4,"fc":0.0,"fp":0.5}]}
{"q":[0.01,-1,1,0,0.5,0]}
"#;

    #[test]
    fn data_mode_matches_the_controller() {
        let cfg = config();
        let (taus, err, s) = run_text(&cfg, AlgorithmArg::Componentwise, ModeArg::Data, INPUT);
        assert_eq!((taus.len(), err.as_str(), s.lines, s.malformed), (4, "", 4, 0));
        let mut d = DataController::new(
            cfg.robot(),
            &cfg.skin().cells,
            &cfg.thresholds(),
            &cfg.gains(),
            Algorithm::ComponentWise,
        );
        d.on_sample(0, 0.5, 0.0);
        d.on_sample(2, 0.2, 0.3);
        assert_eq!(taus[1], d.update(&[0.0, -1.0, 1.0, 0.0, 0.5, 0.0]));
        assert_eq!(taus[0], [0.0; DOF]);
        assert_eq!(taus[3], [0.0; DOF]);
        // Line 3: cell 3 is no longer listed (released), cell 4 (link 5) is touched by proximity.
        d.on_sample(2, 0.0, 0.0);
        d.on_sample(3, 0.0, 0.5);
        assert_eq!(taus[2], d.update(&[0.01, -1.0, 1.0, 0.0, 0.5, 0.0]));
        assert_eq!(d.stats().active_cells, 2);
        let (cw, _, _) = run_text(&cfg, AlgorithmArg::Cellwise, ModeArg::Data, INPUT);
        for (a, b) in cw.iter().zip(&taus) {
            for l in 0..DOF {
                assert!((a[l] - b[l]).abs() <= 1e-12 * (1.0 + b[l].abs()));
            }
        }
    }

    #[test]
    fn event_mode_sees_changes_and_matches_data_mode_without_event_thresholds() {
        let mut cfg = config();
        cfg = cfg
            .with_edits(|f| {
                f.thresholds.f_z_e_th = 0.0;
                f.thresholds.q_e_th = 0.0;
            })
            .expect("a valid edit");
        let (d, _, _) = run_text(&cfg, AlgorithmArg::Componentwise, ModeArg::Data, INPUT);
        let (e, _, s) = run_text(&cfg, AlgorithmArg::Componentwise, ModeArg::Event, INPUT);
        for (a, b) in d.iter().zip(&e) {
            for l in 0..DOF {
                assert!((a[l] - b[l]).abs() <= 1e-12 * (1.0 + a[l].abs()));
            }
        }
        // Line 2: cell 1 force, cell 3 force + proximity; line 3: cell 3 released (2 channels),
        // cell 4 proximity; line 4: cells 1 and 4 released.
        assert_eq!(s.stats.events_applied + s.stats.events_ignored, 3 + 3 + 2);
        assert_eq!(s.stats.joint_events, 2);
    }

    #[test]
    fn malformed_lines_are_reported_by_number_and_the_run_goes_on() {
        let cfg = config();
        let input = "{\"q\":[0,0,0,0,0,0]}\nnot json\n\n{\"q\":[0,0,0]}\n{\"q\":[0,0,0,0,0,0],\"cells\":[{\"id\":99}]}\n\
                     {\"q\":[0,0,0,0,0,0],\"cells\":[{\"id\":1,\"fc\":1},{\"id\":1}]}\n{\"q\":[0,0,0,0,0,0],\"x\":1}\n\
                     {\"q\":[0,-1,1,0,0.5,0],\"cells\":[{\"id\":1,\"fc\":0.5}]}\n";
        let (taus, err, s) = run_text(&cfg, AlgorithmArg::Componentwise, ModeArg::Event, input);
        assert_eq!((taus.len(), s.lines, s.malformed), (2, 7, 5));
        let lines: Vec<&str> = err.lines().collect();
        assert_eq!(lines.len(), 5);
        for (l, n) in lines.iter().zip([2, 4, 5, 6, 7]) {
            assert!(l.starts_with(&format!("line {n}: ")), "{l}");
        }
        assert!(lines[2].contains("unknown cell id 99") && lines[3].contains("listed twice"));
        assert!(taus[1].iter().any(|&t| t != 0.0));
    }
}
