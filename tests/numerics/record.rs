//! Recording files (src/output/record.rs): the mapped writer keeps every record it was given even when
//! its process never gets to close it, and leaves the same bytes as `write_bin`.

use muv::output::record::{BinWriter, EventRow, HEADER, MAGIC, read_bin, trim, write_bin};
use proptest::prelude::*;

fn rows(n: u64) -> Vec<EventRow> {
    (0..n).map(|k| EventRow { step: k * 7, follower: (k % 4) as u32 + 1, seq: k + 1 }).collect()
}

#[test]
fn a_writer_that_is_never_closed_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("log.bin");
    let items = rows(1000);
    let mut w = BinWriter::create(&path, 64).unwrap();
    items.iter().for_each(|x| w.push(x).unwrap());
    // What a SIGKILL does: no destructor, no flush, no trim.
    std::mem::forget(w);
    assert!(std::fs::metadata(&path).unwrap().len() > 4096, "the mapped file has room to grow");
    assert_eq!(read_bin::<EventRow>(&path).unwrap(), items);
    trim(&path).unwrap();
    let reference = dir.path().join("reference.bin");
    write_bin(&reference, &items).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), std::fs::read(&reference).unwrap());
}

#[test]
fn a_restarted_writer_goes_on_after_the_last_record() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("log.bin");
    let items = rows(300);
    let mut w = BinWriter::create(&path, 1 << 16).unwrap();
    items[..120].iter().for_each(|x| w.push(x).unwrap());
    std::mem::forget(w);
    // A record half written when the process died: its bytes are there, the count is not.
    let mut bytes = std::fs::read(&path).unwrap();
    let len = u64::from_le_bytes(bytes[8..16].try_into().unwrap()) as usize;
    bytes[HEADER + len..HEADER + len + 5].copy_from_slice(&[0xff; 5]);
    std::fs::write(&path, &bytes).unwrap();
    let mut w = BinWriter::append(&path, 1 << 16).unwrap();
    items[120..].iter().for_each(|x| w.push(x).unwrap());
    w.finish().unwrap();
    assert_eq!(read_bin::<EventRow>(&path).unwrap(), items);
    assert_eq!(&std::fs::read(&path).unwrap()[..8], MAGIC);
}

#[test]
fn appending_to_a_missing_file_creates_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("new.bin");
    let mut w = BinWriter::append(&path, 0).unwrap();
    w.push(&rows(1)[0]).unwrap();
    drop(w);
    assert_eq!(read_bin::<EventRow>(&path).unwrap(), rows(1));
}

proptest! {
    #[test]
    fn writer_and_write_bin_leave_the_same_bytes(n in 0u64..400, capacity in 0usize..5000) {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.bin"), dir.path().join("b.bin"));
        let items = rows(n);
        let mut w = BinWriter::create(&a, capacity).unwrap();
        items.iter().for_each(|x| w.push(x).unwrap());
        w.finish().unwrap();
        write_bin(&b, &items).unwrap();
        prop_assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        prop_assert_eq!(read_bin::<EventRow>(&a).unwrap(), items);
    }
}

/// A recording is read with its magic and its length checked; an empty,
/// foreign, truncated or corrupt one is an error naming the file and the record.
#[test]
fn bad_recordings_are_errors_naming_file_and_record() {
    use muv::output::record::{EventRow, read_bin, write_bin};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("events.bin");
    let rows: Vec<EventRow> = (0..10).map(|k| EventRow { step: k * 7, follower: 1 + (k % 4) as u32, seq: k }).collect();
    write_bin(&path, &rows).unwrap();
    assert_eq!(read_bin::<EventRow>(&path).unwrap(), rows);
    let good = std::fs::read(&path).unwrap();
    // The streaming reader (`Records`) reads the same records and says the same errors.
    let streamed = |path: &std::path::Path| -> Result<Vec<EventRow>, String> {
        muv::output::record::Records::<EventRow>::open(path)
            .map_err(|e| e.to_string())?
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| e.to_string())
    };
    assert_eq!(streamed(&path).unwrap(), rows);
    let err = |bytes: &[u8]| {
        std::fs::write(&path, bytes).unwrap();
        let e = read_bin::<EventRow>(&path).unwrap_err().to_string();
        assert_eq!(streamed(&path).unwrap_err(), e, "Records and read_bin disagree");
        e
    };
    let e = err(&[]);
    assert!(e.contains("events.bin") && e.contains("not a muv recording"), "{e}");
    let e = err(b"P6 not a recording at all");
    assert!(e.contains("not a muv recording"), "{e}");
    let e = err(&good[..good.len() - 5]);
    assert!(e.contains("events.bin") && e.contains("truncated"), "{e}");
    // The header says fewer bytes than a whole number of records: the last one is cut short.
    let mut cut = good.clone();
    let len = u64::from_le_bytes(cut[8..16].try_into().unwrap()) - 1;
    cut[8..16].copy_from_slice(&len.to_le_bytes());
    let e = err(&cut);
    assert!(e.contains("record 10 (after 9 good ones) is cut short"), "{e}");
}
