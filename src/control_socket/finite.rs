//! Non-finite numbers in requests. JSON has neither NaN nor infinity: a client that has one writes
//! `null` (serde_json, JavaScript), a bare `NaN` / `Infinity` / `-Infinity` (Python's `json`) or a
//! number beyond f64's range (`1e999`). Each gets one message that names the key:
//! "`f_c_th`: NaN and infinities are not allowed" (docs/control-socket.md, "Parameters").

use std::collections::BTreeMap;

use serde::de::Error as _;
use serde::{Deserialize, Deserializer};

/// Longest key quoted in a message [chars]: a request line may hold a 64 KiB key.
const MAX_QUOTED_KEY: usize = 64;

/// The message for a non-finite value of `key` (skinctl's command line and the socket alike).
pub fn not_finite(key: &str) -> String {
    let key: String = key.chars().take(MAX_QUOTED_KEY).collect();
    format!("`{key}`: NaN and infinities are not allowed")
}

/// `set_params`'s `values`: numbers by key; `null` (what JSON writers make of NaN and the
/// infinities) is refused with [`not_finite`].
pub fn finite_values<'de, D: Deserializer<'de>>(d: D) -> Result<BTreeMap<String, f64>, D::Error> {
    BTreeMap::<String, Option<f64>>::deserialize(d)?
        .into_iter()
        .map(|(k, v)| match v {
            Some(v) if v.is_finite() => Ok((k, v)),
            _ => Err(D::Error::custom(format!("{} (JSON has neither; got null)", not_finite(&k)))),
        })
        .collect()
}

/// The first value of a request line that stands for NaN or an infinity outside JSON's grammar (a
/// bare `NaN`, `Infinity`, `-Infinity`, `inf`, or a number that overflows f64), as a message that
/// names the key it belongs to. For lines that did not parse: such a value is why.
pub fn non_finite_in(line: &[u8]) -> Option<String> {
    let mut key: Option<&[u8]> = None;
    let mut last_string: Option<&[u8]> = None;
    let mut i = 0;
    while i < line.len() {
        match line[i] {
            b'"' => {
                let end = string_end(line, i + 1);
                last_string = Some(&line[i + 1..end.min(line.len())]);
                i = end + 1;
            }
            b':' => {
                key = last_string.take();
                i += 1;
            }
            b'-' | b'+' | b'.' | b'0'..=b'9' | b'A'..=b'Z' | b'a'..=b'z' => {
                let end = line[i..].iter().position(|b| !is_token_byte(*b)).map_or(line.len(), |n| i + n);
                let token = &line[i..end];
                if is_non_finite(token) {
                    let named = key.map(|k| String::from_utf8_lossy(k).into_owned());
                    let token = String::from_utf8_lossy(token);
                    return Some(match named {
                        Some(k) => format!("{} (JSON has neither; got {token})", not_finite(&k)),
                        None => format!("`{token}`: NaN and infinities are not allowed (JSON has neither)"),
                    });
                }
                i = end;
            }
            _ => i += 1,
        }
    }
    None
}

/// Index of the closing quote of a string whose first byte is at `from` (`line.len()` if none).
fn string_end(line: &[u8], from: usize) -> usize {
    let mut i = from;
    while i < line.len() {
        match line[i] {
            b'\\' => i += 2,
            b'"' => return i,
            _ => i += 1,
        }
    }
    line.len()
}

fn is_token_byte(b: u8) -> bool {
    b.is_ascii_alphanumeric() || matches!(b, b'-' | b'+' | b'.')
}

/// `NaN`, `Infinity`, `-inf`, ... (any case), or a number too large for f64.
fn is_non_finite(token: &[u8]) -> bool {
    let Ok(text) = std::str::from_utf8(token) else { return false };
    let word = text.trim_start_matches(['-', '+']).to_ascii_lowercase();
    matches!(word.as_str(), "nan" | "inf" | "infinity") || text.parse::<f64>().is_ok_and(f64::is_infinite)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn what_clients_write_for_nan_and_infinity_names_the_key() {
        let cases: [(&str, &str); 6] = [
            (r#"{"cmd":"set_params","values":{"f_c_th":NaN}}"#, "got NaN"),
            (r#"{"cmd":"set_params","values":{"alpha_c": Infinity}}"#, "got Infinity"),
            (r#"{"cmd":"set_params","values":{"f_c_th":0.1,"q_e_th" : -Infinity}}"#, "got -Infinity"),
            (r#"{"cmd":"set_params","values":{"f_z_th":1e999}}"#, "got 1e999"),
            (r#"{"cmd":"set_params","values":{"f_p_th":-1E+400}}"#, "got -1E+400"),
            (r#"{"cmd":"set_baselines","cells":[{"id":1,"baseline":[0.1,nan,0,0]}]}"#, "got nan"),
        ];
        let keys = ["f_c_th", "alpha_c", "q_e_th", "f_z_th", "f_p_th", "baseline"];
        for ((line, got), key) in cases.into_iter().zip(keys) {
            let m = non_finite_in(line.as_bytes()).unwrap_or_else(|| panic!("{line}: not found"));
            assert_eq!(m, format!("`{key}`: NaN and infinities are not allowed (JSON has neither; {got})"));
        }
        assert_eq!(non_finite_in(b"NaN").unwrap(), "`NaN`: NaN and infinities are not allowed (JSON has neither)");
    }

    #[test]
    fn finite_numbers_words_and_strings_are_not_taken_for_nan() {
        for line in [
            r#"{"cmd":"set_params","values":{"f_c_th":1.7976931348623157e308,"alpha_c":-0.0,"x":1e-400}}"#,
            r#"{"cmd":"set_mode","mode":"inference"}"#,
            r#"{"cmd":"set_params","values":{"NaN":"Infinity \" NaN"}}"#,
            r#"{"cmd":"status","x":[true,false,null,99999999999999999999999]}"#,
            "\"unterminated NaN",
        ] {
            assert_eq!(non_finite_in(line.as_bytes()), None, "{line}");
        }
        // Bytes that are not UTF-8 are no number either, and never a panic.
        assert_eq!(non_finite_in(&[b'1', 0xff, b':', 0xfe]), None);
    }

    #[test]
    fn null_values_are_refused_with_the_key_and_long_keys_are_cut() {
        #[derive(Debug, serde::Deserialize)]
        struct V {
            #[serde(deserialize_with = "finite_values")]
            #[allow(dead_code)]
            values: BTreeMap<String, f64>,
        }
        let e = serde_json::from_str::<V>(r#"{"values":{"f_c_th":0.1,"alpha_p":null}}"#).unwrap_err().to_string();
        assert!(e.starts_with("`alpha_p`: NaN and infinities are not allowed (JSON has neither; got null)"), "{e}");
        let v = serde_json::from_str::<V>(r#"{"values":{"f_c_th":0.1,"alpha_p":2}}"#).unwrap();
        assert_eq!(v.values, [("alpha_p".to_string(), 2.0), ("f_c_th".to_string(), 0.1)].into());
        let long = "k".repeat(10_000);
        assert_eq!(not_finite(&long).len(), MAX_QUOTED_KEY + "``: NaN and infinities are not allowed".len());
    }
}
