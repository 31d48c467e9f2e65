//! `skinctl dynamics --config FILE`: rigid-body dynamics of JSON-lines joint states.
//!
//! Each input line `{"q":[6],"qd":[6],"qdd":[6]}` (qd and qdd default to zeros) gives one output
//! line `{"M":[[6]x6],"c":[6],"g":[6],"tau":[6]}` with c = C(q, qd) qd, g = G(q) and
//! tau = M qdd + c + g (inverse dynamics). A malformed line is reported on stderr with its line
//! number and skipped; the exit status is 1 if any line was bad.

use std::io::{BufRead, Write};
use std::process::ExitCode;

use serde::{Deserialize, Serialize};
use skind::model::dynamics::{Dynamics, JointVec};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Configuration file (its `[robot]` section is used).
    #[arg(long)]
    pub config: std::path::PathBuf,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Input {
    q: JointVec,
    #[serde(default)]
    qd: JointVec,
    #[serde(default)]
    qdd: JointVec,
}

#[derive(Serialize)]
struct Output {
    #[serde(rename = "M")]
    m: [[f64; 6]; 6],
    c: JointVec,
    g: JointVec,
    tau: JointVec,
}

/// Evaluates one input line.
pub fn evaluate(dynamics: &Dynamics, line: &str) -> Result<String, String> {
    let input: Input = serde_json::from_str(line).map_err(|e| e.to_string())?;
    if input.q.iter().chain(&input.qd).chain(&input.qdd).any(|v| !v.is_finite()) {
        return Err("q, qd and qdd must be finite".into());
    }
    let m = dynamics.mass_matrix(&input.q);
    let out = Output {
        m: core::array::from_fn(|i| core::array::from_fn(|j| m[(i, j)])),
        c: dynamics.coriolis(&input.q, &input.qd),
        g: dynamics.gravity_torque(&input.q),
        tau: dynamics.inverse_dynamics(&input.q, &input.qd, &input.qdd),
    };
    serde_json::to_string(&out).map_err(|e| e.to_string())
}

/// Runs over any reader/writer pair; returns the number of bad lines.
pub fn run_io(
    dynamics: &Dynamics,
    input: impl BufRead,
    mut out: impl Write,
    mut err: impl Write,
) -> std::io::Result<usize> {
    let mut bad = 0;
    for (n, line) in input.lines().enumerate() {
        let line = line?;
        if line.trim().is_empty() {
            continue;
        }
        match evaluate(dynamics, &line) {
            Ok(s) => writeln!(out, "{s}")?,
            Err(e) => {
                bad += 1;
                writeln!(err, "skinctl dynamics: line {}: {e}", n + 1)?;
            }
        }
    }
    out.flush()?;
    Ok(bad)
}

pub fn run(args: Args) -> ExitCode {
    let config = match skind::config::load(&args.config) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    let dynamics = Dynamics::new(config.robot());
    let stdin = std::io::stdin();
    match run_io(&dynamics, stdin.lock(), std::io::stdout().lock(), std::io::stderr().lock()) {
        Ok(0) => ExitCode::SUCCESS,
        Ok(_) => ExitCode::from(1),
        Err(e) => {
            eprintln!("skinctl dynamics: {e}");
            ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn good_and_bad_lines() {
        let d = Dynamics::new(&skind::model::RobotModel::ur5());
        let input = "{\"q\":[0,0,0,0,0,0]}\nnot json\n\n{\"q\":[0.1,0.2,0.3,0.4,0.5,0.6],\"qd\":[1,1,1,1,1,1],\"qdd\":[1,0,0,0,0,0]}\n{\"q\":[1,2]}\n";
        let (mut out, mut err) = (Vec::new(), Vec::new());
        let bad = run_io(&d, input.as_bytes(), &mut out, &mut err).unwrap();
        assert_eq!(bad, 2);
        let out = String::from_utf8(out).unwrap();
        let err = String::from_utf8(err).unwrap();
        assert_eq!(out.lines().count(), 2);
        assert!(err.contains("line 2:") && err.contains("line 5:"), "{err}");
        let v: serde_json::Value = serde_json::from_str(out.lines().nth(1).unwrap()).unwrap();
        let tau: Vec<f64> = v["tau"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let want = d.inverse_dynamics(&[0.1, 0.2, 0.3, 0.4, 0.5, 0.6], &[1.0; 6], &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        for j in 0..6 {
            assert!((tau[j] - want[j]).abs() < 1e-12 * (1.0 + want[j].abs()), "{tau:?} vs {want:?}");
        }
        assert_eq!(v["M"].as_array().unwrap().len(), 6);
    }
}
