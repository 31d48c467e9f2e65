//! `skinctl thresholds get | set KEY=VALUE...`: the thresholds and gains of Alg. 1, 5 and 6.

use std::fmt::Write as _;
use std::process::ExitCode;

use skind::control_socket::finite::not_finite;
use skind::control_socket::writeback::write_params;
use skind::control_socket::{PARAM_KEYS, Params, Request};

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

/// `KEY=VALUE` with a finite number: NaN and the infinities (`nan`, `inf`, `1e999`) have no JSON
/// form and are refused here, with the daemon's own message.
fn parse_kv(s: &str) -> Result<(String, f64), String> {
    let (k, v) = s.split_once('=').ok_or_else(|| format!("`{s}`: expected KEY=VALUE"))?;
    let (k, v) = (k.trim(), v.trim());
    let v: f64 = v.parse().map_err(|_| format!("`{s}`: `{v}` is not a number"))?;
    if !v.is_finite() {
        return Err(not_finite(k));
    }
    Ok((k.to_string(), v))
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_are_finite_numbers() {
        assert_eq!(parse_kv(" f_c_th = 0.02 "), Ok(("f_c_th".to_string(), 0.02)));
        for v in ["NaN", "nan", "inf", "-inf", "infinity", "-Infinity", "1e999"] {
            assert_eq!(parse_kv(&format!("f_c_th={v}")), Err("`f_c_th`: NaN and infinities are not allowed".into()));
        }
        assert_eq!(parse_kv("alpha_c=x"), Err("`alpha_c=x`: `x` is not a number".into()));
    }
}
