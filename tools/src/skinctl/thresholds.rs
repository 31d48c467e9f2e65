//! `skinctl thresholds get | set KEY=VALUE...`: the thresholds and gains of Alg. 1, 5 and 6.

use std::fmt::Write as _;
use std::process::ExitCode;

use skind::runtime::control_socket::writeback::write_params;
use skind::runtime::control_socket::{PARAM_KEYS, Params, Request};

use super::ctl::{SocketArgs, finish};

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub action: Action,
    #[command(flatten)]
    pub socket: SocketArgs,
}

#[derive(Debug, clap::Subcommand)]
pub enum Action {
    /// Print the current values.
    Get,
    /// Change some values (all applied together at one tick boundary, or none).
    Set {
        /// KEY=VALUE, e.g. f_c_th=0.02 alpha_c=35 (keys: f_c_th f_p_th f_z_th f_z_e_th q_e_th
        /// alpha_c alpha_p; `thresholds.` / `gains.` prefixes allowed).
        #[arg(required = true, value_parser = parse_kv)]
        values: Vec<(String, f64)>,
        /// Also write the values into the --config file, keeping its comments.
        #[arg(long)]
        write_config: bool,
    },
}

fn parse_kv(s: &str) -> Result<(String, f64), String> {
    let (k, v) = s.split_once('=').ok_or_else(|| format!("`{s}`: expected KEY=VALUE"))?;
    let v: f64 = v.trim().parse().map_err(|_| format!("`{s}`: `{v}` is not a number"))?;
    Ok((k.trim().to_string(), v))
}

pub fn run(a: Args) -> ExitCode {
    match a.action {
        Action::Get => {
            let r = a.socket.call(&Request::GetParams);
            finish(&a.socket, r, |r| r.params.as_ref().map(table).unwrap_or_default())
        }
        Action::Set { values, write_config } => {
            if write_config && a.socket.config.is_none() {
                return finish(&a.socket, Err("--write-config needs --config FILE".into()), |_| String::new());
            }
            let r = a.socket.call(&Request::SetParams { values: values.into_iter().collect() });
            let r = r.and_then(|reply| {
                if let (true, Some(cfg), Some(p)) = (write_config, &a.socket.config, &reply.params) {
                    write_params(cfg, p).map_err(|e| format!("applied (v{}), but {e}", reply.version.unwrap_or(0)))?;
                }
                Ok(reply)
            });
            finish(&a.socket, r, |r| {
                let mut s = format!("applied as version {}\n", r.version.unwrap_or(0));
                if let (true, Some(cfg)) = (write_config, &a.socket.config) {
                    let _ = writeln!(s, "written to {}", cfg.display());
                }
                s + &r.params.as_ref().map(table).unwrap_or_default()
            })
        }
    }
}

/// `key = value` lines, in config order.
pub fn table(p: &Params) -> String {
    let mut s = String::new();
    for k in PARAM_KEYS {
        let _ = writeln!(s, "{:<8} {:<10} = {}", Params::section(k).unwrap_or(""), k, p.get(k).unwrap_or(f64::NAN));
    }
    s.trim_end().to_string()
}
