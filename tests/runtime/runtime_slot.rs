//! Multi-thread stress of the latest-value slot: readers never see a torn value, versions never
//! go backwards, and the stamp always belongs to the value it came with.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use skind::runtime::slot::{ReadError, slot};

/// 32 words: far larger than one atomic store, so a torn copy would show mixed words.
type Big = [u64; 32];

#[test]
fn no_torn_reads_under_contention() {
    const WRITES: u64 = 200_000;
    let (mut w, r) = slot::<Big>();
    let done = Arc::new(AtomicBool::new(false));
    let readers: Vec<_> = (0..3)
        .map(|_| {
            let mut r = r.clone();
            let done = done.clone();
            std::thread::spawn(move || {
                let (mut reads, mut contended, mut last_version) = (0u64, 0u64, 0u64);
                while !done.load(Ordering::Acquire) || reads == 0 {
                    match r.read() {
                        Ok(s) => {
                            let k = s.value[0];
                            assert!(s.value.iter().all(|&x| x == k), "torn read: {:?}", s.value);
                            assert_eq!(s.stamp_ns, k * 3, "stamp from another write");
                            assert_eq!(s.version, k, "version is the write count");
                            assert!(s.version >= last_version, "version went backwards");
                            last_version = s.version;
                            reads += 1;
                        }
                        Err(ReadError::Empty) => {}
                        Err(ReadError::Contended) => contended += 1,
                    }
                }
                (reads, contended, last_version)
            })
        })
        .collect();
    for k in 1..=WRITES {
        w.write([k; 32], k * 3);
    }
    done.store(true, Ordering::Release);
    for h in readers {
        let (reads, contended, last) = h.join().unwrap();
        assert!(reads > 0);
        assert!(last <= WRITES);
        eprintln!("reader: {reads} reads, {contended} contended, last version {last}");
    }
    let mut r = r;
    let s = r.read_spin().unwrap();
    assert_eq!((s.value, s.version), ([WRITES; 32], WRITES));
}
