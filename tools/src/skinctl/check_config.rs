//! `skinctl check-config FILE`: validate a configuration and print a summary, or every error.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use skind::config::Config;
use skind::skin::Transport;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Configuration file (one per arm).
    pub file: PathBuf,
}

pub fn run(args: Args) -> ExitCode {
    match skind::config::load(&args.file) {
        Ok(cfg) => {
            print!("{}", summary(&cfg));
            ExitCode::SUCCESS
        }
        Err(errors) => {
            eprintln!("{errors}");
            eprintln!("{}: {} error(s)", args.file.display(), errors.0.len());
            ExitCode::FAILURE
        }
    }
}

/// A readable summary of a valid configuration.
pub fn summary(cfg: &Config) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "{}: ok", cfg.path().display());
    let _ = writeln!(s, "robot      {} (6 joints, standard DH)", cfg.robot().name);
    for (l, (j, lim)) in cfg.robot().dh.iter().zip(&cfg.robot().limits).enumerate() {
        let _ = writeln!(
            s,
            "  joint {}  a {:+.5} m  d {:+.5} m  alpha {:+.4} rad  |qd| <= {:.3} rad/s  |tau| <= {:.0} N m",
            l + 1,
            j.a,
            j.d,
            j.alpha,
            lim.qd_max,
            lim.tau_max
        );
    }
    let _ = writeln!(
        s,
        "skin       {} cells, {} mode at {} Hz; events: force > {} counts, proximity > {} counts",
        cfg.skin().cells.len(),
        match cfg.skin().mode {
            skind::skin::SkinMode::Data => "data",
            skind::skin::SkinMode::Event => "event",
        },
        cfg.skin().sample_rate_hz,
        cfg.skin().event_delta_force,
        cfg.skin().event_delta_proximity
    );
    for b in &cfg.skin().boxes {
        let n = cfg.skin().cells.iter().filter(|c| c.box_id == b.id).count();
        match b.transport {
            Transport::Udp => {
                let _ = writeln!(
                    s,
                    "  box {}  udp  listen {}  from {}  commands to {}  ({n} cells)",
                    b.id,
                    b.listen.as_deref().unwrap_or("-"),
                    b.source,
                    b.command.as_deref().unwrap_or("-")
                );
            }
            Transport::Ethernet => {
                let _ = writeln!(
                    s,
                    "  box {}  ethernet  interface {}  from {}  ({n} cells)",
                    b.id,
                    b.interface.as_deref().unwrap_or("-"),
                    b.source
                );
            }
        }
    }
    let mut per_link = [0usize; 7];
    for c in &cfg.skin().cells {
        per_link[c.link] += 1;
    }
    let links: Vec<String> =
        (1..=6).filter(|&k| per_link[k] > 0).map(|k| format!("link {k}: {}", per_link[k])).collect();
    let _ = writeln!(s, "  cells per link  {}", links.join(", "));
    let t = &cfg.thresholds();
    let _ = writeln!(
        s,
        "thresholds F_c,th {}  F_p,th {}  F_z,th {} N  F_z,e,th {} N  q_e,th {} rad",
        t.f_c_th, t.f_p_th, t.f_z_th, t.f_z_e_th, t.q_e_th
    );
    let _ = writeln!(s, "gains      alpha_c {}  alpha_p {}", cfg.gains().alpha_c, cfg.gains().alpha_p);
    let r = cfg.rtde();
    let _ = writeln!(
        s,
        "rtde       {}:{}  up to {} Hz  input registers from {}  script port {}",
        r.host, r.port, r.frequency, r.input_register_base, r.script_port
    );
    let rt = cfg.runtime();
    let _ = writeln!(
        s,
        "runtime    period {} us  core {}  SCHED_FIFO {}  recovery {}",
        rt.period_us,
        rt.core.map_or("any".to_string(), |c| c.to_string()),
        rt.rt_priority,
        rt.recovery.name()
    );
    let _ = writeln!(s, "control    behaviour {}", cfg.file().control.behaviour);
    s
}
