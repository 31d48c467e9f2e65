//! From TOML text to a checked [`Config`]: every problem of the file and its cells file is
//! found and located; an edited schema ([`Config::with_edits`]) is checked the same way.

use std::path::{Path, PathBuf};

use toml_edit::Document;

use super::error::{ConfigError, ConfigErrors};
use super::locate::{self, LineIndex, Seg};
use super::read::{self, FileKind};
use super::schema::{CellEntry, CellsFile, ConfigFile};
use super::validate::{self, Problems};
use super::validated::Config;

struct Source {
    path: PathBuf,
    text: String,
}

impl Source {
    /// Locates every problem of this file: the document is parsed and its line starts are found
    /// once, so this is linear in the file's size and the number of problems.
    fn problems(&self, problems: Problems) -> Vec<ConfigError> {
        if problems.0.is_empty() {
            return Vec::new();
        }
        let doc = Document::parse(self.text.as_str()).ok();
        let lines = LineIndex::new(&self.text);
        problems
            .0
            .into_iter()
            .map(|p| {
                let (line, column) =
                    doc.as_ref().and_then(|d| locate::span_of(d, &p.path)).map_or((0, 0), |pos| lines.line_col(pos));
                ConfigError { file: self.path.clone(), line, column, key: locate::render(&p.path), message: p.message }
            })
            .collect()
    }

    /// Deserialises the file, or reports every entry that does not fit the schema, not only the
    /// first: each error serde stops at is reported, repaired in a working copy of the text, and
    /// the rest read again, up to [`MAX_SCHEMA_ERRORS`]:
    /// - a wrong value is replaced by one of the expected type, in its place;
    /// - an unknown key (or anything else an entry can be blamed for) is blanked out, its bytes
    ///   replaced by spaces, so that the places of the rest stay where they are;
    /// - a missing key is inserted below its table's header (a line the places of later errors
    ///   are corrected for), so that a typo'd key gives both its errors and the rest is read.
    ///
    /// The entries that fit are returned with the errors (`Err((errors, Some(value)))`) so their
    /// values can still be checked; a syntax error, or one nothing can be repaired for, ends the
    /// reading.
    fn deserialize<T: serde::de::DeserializeOwned>(&self) -> Result<T, (Vec<ConfigError>, Option<T>)> {
        let mut text = self.text.clone();
        let mut errors = Vec::new();
        let original = Document::parse(self.text.as_str()).ok();
        let lines = LineIndex::new(&self.text);
        // Byte ranges of the working copy inserted by the repairs, in its current coordinates.
        let mut inserted: Vec<std::ops::Range<usize>> = Vec::new();
        loop {
            let e = match toml::from_str::<T>(&text) {
                Ok(v) if errors.is_empty() => return Ok(v),
                Ok(v) => return Err((errors, Some(v))),
                Err(e) => e,
            };
            let span = e.span();
            // An error inside a stand-in of ours (a key inserted with a value of the wrong type)
            // is repaired, not reported.
            let ours = span.as_ref().is_some_and(|s| inserted.iter().any(|r| r.start <= s.start && s.end <= r.end));
            if !ours {
                let at_original = span.as_ref().map(|s| {
                    let shift: usize = inserted.iter().filter(|r| r.end <= s.start).map(|r| r.len()).sum();
                    s.start - shift..s.end - shift
                });
                let located = at_original.map(|span| {
                    let (l, c) = lines.line_col(span.start);
                    match &original {
                        // The innermost key, value or table that holds the span; a span that
                        // only the whole document holds (a missing top-level table) has no key
                        // and no place.
                        Some(doc) => locate::path_at(doc, span).map_or((0, 0, String::new()), |key| (l, c, key)),
                        // Not TOML at all: the place of the syntax error.
                        None => (l, c, String::new()),
                    }
                });
                let (line, column, key) = located.unwrap_or((0, 0, String::new()));
                errors.push(ConfigError {
                    file: self.path.clone(),
                    line,
                    column,
                    key,
                    message: plain_types(e.message()),
                });
            }
            if errors.len() >= MAX_SCHEMA_ERRORS {
                return Err((errors, None));
            }
            let Some(span) = span else { return Err((errors, None)) };
            if let Some(value) = placeholder(e.message()).filter(|v| v.len() <= span.len()) {
                text.replace_range(span.clone(), &format!("{value:<width$}", width = span.len()));
                continue;
            }
            if let Some(key) = e.message().strip_prefix("missing field `").and_then(|m| m.split('`').next()) {
                // Below the header of the table that misses it (a `[table]` or `[[table]]` line).
                let line_start = text[..span.start.min(text.len())].rfind('\n').map_or(0, |i| i + 1);
                let line_end = text[line_start..].find('\n').map_or(text.len(), |i| line_start + i);
                if !text[line_start..line_end].trim_start().starts_with('[') || inserted.len() >= MAX_SCHEMA_ERRORS {
                    return Err((errors, None));
                }
                // Room for any stand-in value (`false` is the longest).
                let line = format!("\n{key} = 0.000");
                for r in inserted.iter_mut().filter(|r| r.start >= line_end) {
                    *r = r.start + line.len()..r.end + line.len();
                }
                text.insert_str(line_end, &line);
                inserted.push(line_end..line_end + line.len());
                continue;
            }
            let blanked = Document::parse(text.as_str()).ok().and_then(|doc| locate::entry_at(&doc, span));
            let Some(r) = blanked else { return Err((errors, None)) };
            // Byte for byte: a character of several bytes becomes as many spaces.
            let blank: String = text[r.clone()]
                .chars()
                .flat_map(|c| std::iter::repeat_n(if c == '\n' { '\n' } else { ' ' }, c.len_utf8()))
                .collect();
            text.replace_range(r, &blank);
        }
    }
}

/// At most this many schema errors (unknown keys, wrong types) are reported for one file.
pub const MAX_SCHEMA_ERRORS: usize = 100;

/// A TOML value of the type a serde "invalid type / invalid value ..., expected T" message asks
/// for, to stand in for a wrong one while the rest of the file is checked.
fn placeholder(message: &str) -> Option<&'static str> {
    if !(message.starts_with("invalid type") || message.starts_with("invalid value")) {
        return None;
    }
    let expected = message.rsplit("expected ").next()?;
    Some(match expected {
        e if e.starts_with("f64") || e.starts_with("f32") => "0.0",
        e if e.starts_with('u') || e.starts_with('i') => "0",
        e if e.contains("string") => "\"\"",
        e if e.contains("bool") => "false",
        e if e.contains("sequence") || e.contains("array") => "[]",
        _ => return None,
    })
}

/// serde names Rust types; say what a config author can write instead.
fn plain_types(message: &str) -> String {
    let mut m = message.trim_end().to_string();
    for (rust, plain) in [
        ("expected u64", "expected a non-negative integer"),
        ("expected usize", "expected a non-negative integer"),
        ("expected u16", "expected an integer in 0..=65535"),
        ("expected u8", "expected an integer in 0..=255"),
        ("expected i32", "expected an integer"),
        ("expected f64", "expected a number"),
    ] {
        m = m.replace(rust, plain);
    }
    m
}

/// The file at `path` through the bounded reader, or an error naming the path.
fn read(path: &Path, kind: FileKind) -> Result<Source, ConfigError> {
    read::read_text(path, kind).map(|text| Source { path: path.to_path_buf(), text }).map_err(|message| ConfigError {
        file: path.to_path_buf(),
        line: 0,
        column: 0,
        key: String::new(),
        message,
    })
}

pub fn load(path: &Path) -> Result<Config, ConfigErrors> {
    let src = read(path, FileKind::Config).map_err(|e| ConfigErrors(vec![e]))?;
    resolve(src, &mut |p| read(p, FileKind::Cells))
}

pub fn parse(text: &str, path: &Path) -> Result<Config, ConfigErrors> {
    resolve(Source { path: path.to_path_buf(), text: text.to_string() }, &mut |p| read(p, FileKind::Cells))
}

/// [`parse`] with the cells file's text from `cells_file` (given the path the config names,
/// relative to `path`'s directory; `Err` is the message why it cannot be read) instead of the
/// file system.
pub fn parse_with(
    text: &str,
    path: &Path,
    cells_file: &mut dyn FnMut(&Path) -> Result<String, String>,
) -> Result<Config, ConfigErrors> {
    let mut read_cells = |p: &Path| {
        cells_file(p).map(|text| Source { path: p.to_path_buf(), text }).map_err(|message| ConfigError {
            file: p.to_path_buf(),
            line: 0,
            column: 0,
            key: String::new(),
            message: format!("cannot read the file: {message}"),
        })
    };
    resolve(Source { path: path.to_path_buf(), text: text.to_string() }, &mut read_cells)
}

/// Checks and resolves `src`; `read_cells` reads the cells file it names.
fn resolve(
    src: Source,
    read_cells: &mut dyn FnMut(&Path) -> Result<Source, ConfigError>,
) -> Result<Config, ConfigErrors> {
    // Entries that do not fit the schema are reported, and the rest still checked.
    let (file, schema_errors): (ConfigFile, _) = match src.deserialize() {
        Ok(file) => (file, Vec::new()),
        Err((errors, Some(file))) => (file, errors),
        Err((errors, None)) => return Err(ConfigErrors(errors)),
    };
    // A value that stood in for a wrong one is not checked again.
    let wrong_keys: Vec<String> = schema_errors
        .iter()
        .filter(|e| !e.key.is_empty())
        .map(|e| match e.message.strip_prefix("missing field `").and_then(|m| m.split('`').next()) {
            Some(missing) => format!("{}.{missing}", e.key),
            None => e.key.clone(),
        })
        .collect();
    let mut problems = Problems::default();
    validate::check(&file, &mut problems);
    super::host::check(&file, super::host::configured_cpus(), &mut problems);

    let box_ids: Vec<u16> = file.skin.boxes.iter().map(|b| b.id).collect();
    let max_offset = validate::cell_offset_limit(&file);
    let mut cell_errors = Vec::new();
    let rows: Vec<CellEntry> = match &file.skin.cells_file {
        Some(rel) => {
            let cells_path = src.path.parent().unwrap_or(Path::new(".")).join(rel);
            match read_cells(&cells_path) {
                Ok(cells_src) => match cells_src.deserialize::<CellsFile>() {
                    Ok(cf) => {
                        let mut p = Problems::default();
                        validate::check_cells(&cf.cells, &box_ids, max_offset, &[Seg::Key("cell")], &mut p);
                        cell_errors = cells_src.problems(p);
                        cf.cells
                    }
                    Err((errors, cf)) => {
                        cell_errors = errors;
                        if let Some(cf) = cf {
                            let mut p = Problems::default();
                            validate::check_cells(&cf.cells, &box_ids, max_offset, &[Seg::Key("cell")], &mut p);
                            cell_errors.extend(cells_src.problems(p));
                        }
                        Vec::new()
                    }
                },
                Err(e) => {
                    // Reported at `cells_file`, naming the file it points to.
                    let message = format!("{}: {}", cells_path.display(), e.message);
                    problems.push(vec![Seg::Key("skin"), Seg::Key("cells_file")], message);
                    Vec::new()
                }
            }
        }
        None => {
            let root = [Seg::Key("skin"), Seg::Key("cell")];
            validate::check_cells(&file.skin.cells, &box_ids, max_offset, &root, &mut problems);
            file.skin.cells.clone()
        }
    };
    check_reach(&file, &rows, &mut problems);
    let mut errors = schema_errors;
    let under = |key: &str, k: &str| key == k || key.starts_with(&format!("{k}.")) || key.starts_with(&format!("{k}["));
    errors.extend(src.problems(problems).into_iter().filter(|e| !wrong_keys.iter().any(|k| under(&e.key, k))));
    // In the file's order (the schema's and the values' errors of one file interleave).
    errors.sort_by_key(|e| (e.line == 0, e.line, e.column));
    errors.extend(cell_errors);
    if !errors.is_empty() {
        return Err(ConfigErrors(errors));
    }

    Ok(Config::build(src.path, file, rows))
}

/// Alg. 1's thresholds against what the cells can report (`skinctl thresholds set` checks the
/// same); a threshold outside its range is reported once, by the range.
fn check_reach(file: &ConfigFile, rows: &[CellEntry], problems: &mut Problems) {
    if let Some(reach) = super::reach::FusionReach::of_cells(rows) {
        let t = &file.thresholds;
        let in_range = |key: &str| match key {
            "f_c_th" => super::ranges::F_C_TH.contains(t.f_c_th),
            _ => super::ranges::F_P_TH.contains(t.f_p_th),
        };
        for (key, message) in reach.check(t).into_iter().filter(|(key, _)| in_range(key)) {
            problems.push(vec![Seg::Key("thresholds"), Seg::Key(key)], message);
        }
    }
}

impl Config {
    /// This configuration with `edit` applied to its schema, checked again as a loaded file is
    /// (the cell rows stay). Errors name the file and key, without a line.
    pub fn with_edits(&self, edit: impl FnOnce(&mut ConfigFile)) -> Result<Config, ConfigErrors> {
        let mut file = self.file().clone();
        edit(&mut file);
        revalidate(self.path(), file, self.cell_rows().to_vec())
    }

    /// This configuration with the cell table `rows` (in place of the inline rows or the cells
    /// file's), checked again.
    pub fn with_cells(&self, rows: Vec<CellEntry>) -> Result<Config, ConfigErrors> {
        let mut file = self.file().clone();
        if file.skin.cells_file.is_none() {
            file.skin.cells = rows.clone();
        }
        revalidate(self.path(), file, rows)
    }
}

/// Checks an edited schema `file` with the cell rows `rows` (inline in the file, or those its
/// cells file gave) as [`resolve`] checks a read one, and builds the [`Config`]. The errors name
/// the file and the key; there is no text to place them in.
pub(super) fn revalidate(path: &Path, file: ConfigFile, rows: Vec<CellEntry>) -> Result<Config, ConfigErrors> {
    let mut problems = Problems::default();
    validate::check(&file, &mut problems);
    super::host::check(&file, super::host::configured_cpus(), &mut problems);
    let box_ids: Vec<u16> = file.skin.boxes.iter().map(|b| b.id).collect();
    let max_offset = validate::cell_offset_limit(&file);
    let root: &[Seg] =
        if file.skin.cells_file.is_some() { &[Seg::Key("cell")] } else { &[Seg::Key("skin"), Seg::Key("cell")] };
    validate::check_cells(&rows, &box_ids, max_offset, root, &mut problems);
    check_reach(&file, &rows, &mut problems);
    let errors = Source { path: path.to_path_buf(), text: String::new() }.problems(problems);
    if !errors.is_empty() {
        return Err(ConfigErrors(errors));
    }
    Ok(Config::build(path.to_path_buf(), file, rows))
}
