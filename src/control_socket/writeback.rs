//! Writes thresholds, gains and cell baselines back into the config files, keeping every comment
//! and the layout (toml_edit). Used by skinctl, which runs with the operator's permissions (the
//! service itself sees /etc/skind read-only). Files are replaced atomically (write + rename).

use std::path::{Path, PathBuf};

use toml_edit::{DocumentMut, Item, TableLike, Value, value};

use super::params::{PARAM_KEYS, Params};
use super::proto::CellBaseline;

/// Sets every threshold and gain of `params` in the config file at `path`.
pub fn write_params(path: &Path, params: &Params) -> Result<(), String> {
    let mut doc = read(path)?;
    set_params(&mut doc, params).map_err(|e| format!("{}: {e}", path.display()))?;
    write(path, &doc)
}

/// [`write_params`] on config text: the text with every threshold and gain of `params` set.
pub fn params_into(text: &str, params: &Params) -> Result<String, String> {
    let mut doc = text.parse::<DocumentMut>().map_err(|e| e.to_string())?;
    set_params(&mut doc, params)?;
    Ok(doc.to_string())
}

fn set_params(doc: &mut DocumentMut, params: &Params) -> Result<(), String> {
    for key in PARAM_KEYS {
        let section = Params::section(key).unwrap_or("thresholds");
        let v = params.get(key).unwrap_or_default();
        let table =
            doc.get_mut(section).and_then(Item::as_table_like_mut).ok_or_else(|| format!("no [{section}] table"))?;
        set_keeping_decor(table.entry(key).or_insert(value(v)), Value::from(v));
    }
    Ok(())
}

/// Sets `[skin] event_delta_force` and `event_delta_proximity` (the boxes' send-on-delta
/// thresholds, raw counts) in the config file at `path`.
pub fn write_event_deltas(path: &Path, force: u16, proximity: u16) -> Result<(), String> {
    let mut doc = read(path)?;
    set_event_deltas(&mut doc, force, proximity).map_err(|e| format!("{}: {e}", path.display()))?;
    write(path, &doc)
}

/// [`write_event_deltas`] on config text.
pub fn event_deltas_into(text: &str, force: u16, proximity: u16) -> Result<String, String> {
    let mut doc = text.parse::<DocumentMut>().map_err(|e| e.to_string())?;
    set_event_deltas(&mut doc, force, proximity)?;
    Ok(doc.to_string())
}

fn set_event_deltas(doc: &mut DocumentMut, force: u16, proximity: u16) -> Result<(), String> {
    let skin = doc.get_mut("skin").and_then(Item::as_table_like_mut).ok_or("no [skin] table")?;
    for (key, v) in [("event_delta_force", force), ("event_delta_proximity", proximity)] {
        let v = i64::from(v);
        set_keeping_decor(skin.entry(key).or_insert(value(v)), Value::from(v));
    }
    Ok(())
}

/// Sets `baseline` of the given cells in the cell table: the `cells_file` the config names, or its
/// inline `[[skin.cell]]` rows. Returns the file written and the ids it did not find.
pub fn write_baselines(config: &Path, cells: &[CellBaseline]) -> Result<(PathBuf, Vec<u16>), String> {
    let doc = read(config)?;
    let (path, mut target, inline) = match cells_file_of(&doc) {
        Some(f) => {
            let p = config.parent().unwrap_or(Path::new(".")).join(f);
            let d = read(&p)?;
            (p, d, false)
        }
        None => (config.to_path_buf(), doc, true),
    };
    let missing = set_baselines(&mut target, inline, cells).map_err(|e| format!("{}: {e}", path.display()))?;
    write(&path, &target)?;
    Ok((path, missing))
}

/// The `skin.cells_file` a config's text names, if any (where [`baselines_into`] must write).
pub fn cells_file_in(text: &str) -> Result<Option<PathBuf>, String> {
    let doc = text.parse::<DocumentMut>().map_err(|e| e.to_string())?;
    Ok(cells_file_of(&doc))
}

/// [`write_baselines`] on the text of the file that holds the cell rows: a config's inline
/// `[[skin.cell]]` rows (`inline`), or a cells file's `[[cell]]` rows. Returns the text and the
/// ids it did not find.
pub fn baselines_into(text: &str, inline: bool, cells: &[CellBaseline]) -> Result<(String, Vec<u16>), String> {
    let mut doc = text.parse::<DocumentMut>().map_err(|e| e.to_string())?;
    let missing = set_baselines(&mut doc, inline, cells)?;
    Ok((doc.to_string(), missing))
}

fn cells_file_of(doc: &DocumentMut) -> Option<PathBuf> {
    doc.get("skin").and_then(|s| s.get("cells_file")).and_then(Item::as_str).map(PathBuf::from)
}

fn set_baselines(doc: &mut DocumentMut, inline: bool, cells: &[CellBaseline]) -> Result<Vec<u16>, String> {
    let rows = if inline { doc.get_mut("skin").and_then(|s| s.get_mut("cell")) } else { doc.get_mut("cell") };
    // The rows as `[[cell]]` tables, or as an array of inline tables (`cell = [{ id = 1, .. }]`),
    // which the config accepts alike.
    let (mut rows, inline_tables): (Vec<&mut dyn TableLike>, bool) = match rows {
        Some(Item::ArrayOfTables(a)) => (a.iter_mut().map(|t| t as &mut dyn TableLike).collect(), false),
        Some(Item::Value(Value::Array(a))) => {
            (a.iter_mut().filter_map(Value::as_inline_table_mut).map(|t| t as &mut dyn TableLike).collect(), true)
        }
        _ => return Err("no cell rows".into()),
    };
    let mut missing = Vec::new();
    for c in cells {
        let row = rows.iter_mut().find(|t| t.get("id").and_then(Item::as_integer) == Some(i64::from(c.id)));
        match row {
            Some(t) => {
                let arr: toml_edit::Array = c.baseline.iter().map(|&b| round(b)).collect();
                set_keeping_decor(t.entry("baseline").or_insert(value(arr.clone())), Value::Array(arr));
                if inline_tables {
                    t.fmt(); // `{ id = 3, link = 3, baseline = [..] }`, not `link = 3 , baseline`
                }
            }
            None => missing.push(c.id),
        }
    }
    Ok(missing)
}

/// A baseline as it is written: six decimals are far below a count (1/65536 = 1.5e-5) and keep
/// the file readable.
pub fn round(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

fn set_keeping_decor(item: &mut Item, mut new: Value) {
    if let Some(old) = item.as_value() {
        *new.decor_mut() = old.decor().clone();
    }
    *item = Item::Value(new);
}

fn read(path: &Path) -> Result<DocumentMut, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    text.parse::<DocumentMut>().map_err(|e| format!("{}: {e}", path.display()))
}

fn write(path: &Path, doc: &DocumentMut) -> Result<(), String> {
    let tmp = path.with_extension("toml.skinctl-tmp");
    std::fs::write(&tmp, doc.to_string()).map_err(|e| format!("{}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "# top comment\n[thresholds]\nf_c_th = 0.015    # F_c,th: noise\nf_p_th = 0.05\nf_z_th = 0.2\nf_z_e_th = 0.05\nq_e_th = 0.0005\n\n[gains]  # gains\nalpha_c = 40.0 # alpha_c\nalpha_p = 5.0\n\n[skin]\nmode = \"data\"\n[[skin.cell]]\nid = 3 # three\nbaseline = [0.004, 0.004, 0.004, 0.01] # old\n";

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("skind-writeback-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d.join("arm.toml")
    }

    #[test]
    fn params_are_written_and_comments_kept() {
        let path = tmp("params");
        std::fs::write(&path, TEXT).unwrap();
        let mut p = Params::from_words([0.015, 0.05, 0.2, 0.05, 0.0005, 40.0, 5.0]);
        p.set("f_c_th", 0.0123).unwrap();
        p.set("alpha_c", 35.5).unwrap();
        write_params(&path, &p).unwrap();
        let out = std::fs::read_to_string(&path).unwrap();
        assert!(out.contains("f_c_th = 0.0123    # F_c,th: noise\n"), "{out}");
        assert!(out.contains("alpha_c = 35.5 # alpha_c\n"), "{out}");
        assert!(out.starts_with("# top comment\n[thresholds]\n"));
        assert!(out.contains("[gains]  # gains\n"));
        assert_eq!(out.replace("0.0123", "0.015").replace("35.5", "40.0"), TEXT);
        std::fs::remove_dir_all(path.parent().unwrap()).ok();
    }

    #[test]
    fn event_deltas_are_written_into_skin() {
        let path = tmp("deltas");
        std::fs::write(&path, TEXT.replace("mode = \"data\"\n", "mode = \"data\"\nevent_delta_force = 5 # force\n"))
            .unwrap();
        write_event_deltas(&path, 7, 180).unwrap();
        let out = std::fs::read_to_string(&path).unwrap();
        assert!(out.contains("event_delta_force = 7 # force\n"), "{out}");
        assert!(out.contains("event_delta_proximity = 180\n"), "{out}");
        // Still a valid [skin] table with its cell rows.
        assert!(out.contains("[[skin.cell]]\nid = 3 # three\n"), "{out}");
        std::fs::remove_dir_all(path.parent().unwrap()).ok();
    }

    /// TOML allows the cell rows as an array of inline tables, and the config accepts them so:
    /// their baselines are written in place, comments kept.
    #[test]
    fn baselines_of_cell_rows_written_as_inline_tables_are_written() {
        let path = tmp("inline-array");
        let text = "[skin]\nmode = \"data\"\ncell = [\n  { id = 3, link = 3 }, # three\n  { id = 4, link = 3, baseline = [0.0, 0.0, 0.0, 0.0] },\n]\n";
        std::fs::write(&path, text).unwrap();
        let cells = [
            CellBaseline { id: 3, baseline: [0.004, 0.005, 0.003, 0.0095] },
            CellBaseline { id: 4, baseline: [0.1, 0.2, 0.3, 0.4] },
        ];
        let (file, missing) = write_baselines(&path, &cells).expect("rows as inline tables take baselines");
        assert_eq!((file, missing), (path.clone(), vec![]));
        let out = std::fs::read_to_string(&path).unwrap();
        assert!(out.contains("{ id = 3, link = 3, baseline = [0.004, 0.005, 0.003, 0.0095] }, # three\n"), "{out}");
        assert!(out.contains("{ id = 4, link = 3, baseline = [0.1, 0.2, 0.3, 0.4] },\n"), "{out}");
        std::fs::remove_dir_all(path.parent().unwrap()).ok();
    }

    #[test]
    fn inline_baselines_are_written_and_unknown_ids_reported() {
        let path = tmp("baselines");
        std::fs::write(&path, TEXT).unwrap();
        let cells = [
            CellBaseline { id: 3, baseline: [0.0041234567, 0.005, 0.003, 0.0095] },
            CellBaseline { id: 99, baseline: [0.0; 4] },
        ];
        let (file, missing) = write_baselines(&path, &cells).unwrap();
        assert_eq!((file, missing), (path.clone(), vec![99]));
        let out = std::fs::read_to_string(&path).unwrap();
        assert!(out.contains("baseline = [0.004123, 0.005, 0.003, 0.0095] # old\n"), "{out}");
        assert!(out.contains("id = 3 # three\n"));
        std::fs::remove_dir_all(path.parent().unwrap()).ok();
    }
}
