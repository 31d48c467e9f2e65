//! A copy of a config file with the addresses of a [`loopback_config`](super::loopback_config)
//! written in (comments kept, toml_edit), for running the `skind` binary and `skinctl` against
//! in-process simulators: RTDE ports, every box's listen/command/source address, the control
//! socket, and `cells_file` made absolute so that the copy can live anywhere.

use std::path::Path;

use toml_edit::{DocumentMut, value};

use skind::config::Config;

/// Writes `original` to `dst` with `cfg`'s loopback addresses and `control_socket`.
pub fn write_config_file(
    original: &Path,
    cfg: &Config,
    control_socket: Option<&Path>,
    dst: &Path,
) -> Result<(), String> {
    let text = skind::config::read_text(original, skind::config::FileKind::Config)
        .map_err(|e| format!("{}: {e}", original.display()))?;
    let mut doc: DocumentMut = text.parse().map_err(|e| format!("{}: {e}", original.display()))?;
    let rtde = &mut doc["rtde"];
    rtde["host"] = value(cfg.rtde().host.as_str());
    rtde["port"] = value(i64::from(cfg.rtde().port));
    rtde["script_port"] = value(i64::from(cfg.rtde().script_port));
    rtde["dashboard_port"] = value(i64::from(cfg.rtde().dashboard_port));
    let boxes = doc["skin"]["box"].as_array_of_tables_mut().ok_or("the config has no [[skin.box]] tables")?;
    for (t, b) in boxes.iter_mut().zip(&cfg.skin().boxes) {
        t["transport"] = value("udp");
        t.remove("interface");
        t["source"] = value(b.source.as_str());
        if let Some(l) = &b.listen {
            t["listen"] = value(l.as_str());
        }
        if let Some(c) = &b.command {
            t["command"] = value(c.as_str());
        }
    }
    if let Some(f) = doc["skin"].get("cells_file").and_then(|v| v.as_str()) {
        let abs = original.parent().unwrap_or(Path::new(".")).join(f);
        let abs = abs.canonicalize().map_err(|e| format!("{}: {e}", abs.display()))?;
        doc["skin"]["cells_file"] = value(abs.to_string_lossy().as_ref());
    }
    if let Some(s) = control_socket {
        doc["runtime"]["control_socket"] = value(s.to_string_lossy().as_ref());
    }
    std::fs::write(dst, doc.to_string()).map_err(|e| format!("{}: {e}", dst.display()))
}
