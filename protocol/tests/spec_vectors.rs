//! SPEC.md's hex vectors decode to their documented values and re-encode to the same bytes.
mod common;

use common::{Expected, encode, expected, hex_block, spec_vectors};
use skin_protocol::*;

const SPEC: &str = include_str!("../SPEC.md");

#[test]
fn every_documented_vector_is_in_spec_and_vice_versa() {
    let mut spec: Vec<String> = spec_vectors(SPEC).into_iter().map(|(n, _)| n).collect();
    let mut exp: Vec<String> = expected().into_iter().map(|(n, _)| n.to_string()).collect();
    spec.sort();
    exp.sort();
    assert_eq!(spec, exp, "SPEC.md vector names differ from tests/common/mod.rs");
    assert_eq!(spec.len(), 18);
}

#[test]
fn spec_vectors_decode_to_documented_values() {
    let exp = expected();
    for (name, bytes) in spec_vectors(SPEC) {
        let (_, e) = exp.iter().find(|(n, _)| *n == name).expect("documented");
        match e {
            Expected::Record(r) => {
                assert_eq!(Record::parse(&bytes), Ok(*r), "{name}");
                assert_eq!(usize::from(bytes[1]), bytes.len(), "{name}: length byte");
            }
            Expected::Frame { eth, header, records, .. } => {
                let (h, recs) = match eth {
                    Some(want) => {
                        let (got, h, recs) = decode_ethernet(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
                        assert_eq!(got, *want, "{name}: ethernet header");
                        (h, recs)
                    }
                    None => decode(&bytes).unwrap_or_else(|e| panic!("{name}: {e}")),
                };
                assert_eq!(h, *header, "{name}: header");
                let got: Vec<Record> = recs.collect();
                assert_eq!(&got, records, "{name}: records");
            }
        }
    }
}

#[test]
fn spec_vectors_reencode_to_the_same_bytes() {
    let exp = expected();
    for (name, bytes) in spec_vectors(SPEC) {
        let (_, e) = exp.iter().find(|(n, _)| *n == name).expect("documented");
        if let Expected::Frame { reencodes: false, .. } = e {
            continue;
        }
        let enc = encode(e);
        assert_eq!(enc, bytes, "{name}: re-encoded bytes differ; expected block:\n{}", hex_block(&name, &enc));
    }
}

#[test]
fn forward_compat_vector_skips_unknown_and_extended_records() {
    let (_, bytes) = spec_vectors(SPEC).into_iter().find(|(n, _)| n == "frame-forward-compat").expect("vector");
    let (h, recs) = decode(&bytes).expect("decodes");
    assert_eq!(h.flags.unknown_bits(), 0x80);
    assert!(h.flags.contains(Flags::OVERFLOW));
    let kinds: Vec<RecordType> = recs.map(|r| r.kind()).collect();
    assert_eq!(kinds, [RecordType::Unknown(0x7E), RecordType::Data, RecordType::Event]);
}

/// Prints the blocks for SPEC.md: `cargo test -p skin-protocol --test spec_vectors -- --ignored --nocapture`.
#[test]
#[ignore]
fn print_vectors() {
    for (name, e) in expected() {
        if let Expected::Frame { reencodes: false, .. } = e {
            continue;
        }
        println!("{}", hex_block(name, &encode(&e)));
    }
}
