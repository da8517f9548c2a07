//! `muv export RUN_DIR --parquet [DIR]`: every Parquet file read back with the `parquet` crate's
//! reader holds the rows of its CSV view, cell for cell (the same f64 bits, flags as booleans,
//! an empty cell as a null), for a run with a kill, a restart, lossy links (age columns) and a
//! thruster fault; a directory that is not a run is refused with exit 2.

use std::path::Path;

use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::record::Field;

use crate::common::{muv, muv_into_ok, scenario};

/// One CSV cell against one Parquet field: a number of the same bits, 0/1 for a flag, empty
/// for a null.
fn same(cell: &str, field: &Field) -> bool {
    match field {
        Field::Null => cell.is_empty(),
        Field::Bool(b) => cell == if *b { "1" } else { "0" },
        Field::Int(i) => cell.parse::<i64>() == Ok(i64::from(*i)),
        Field::Long(i) => cell.parse::<i64>() == Ok(*i),
        Field::Double(x) => cell.parse::<f64>().is_ok_and(|c| c.to_bits() == x.to_bits()),
        _ => false,
    }
}

/// The Parquet file's columns and rows are the CSV file's; returns the rows.
fn compare(csv: &Path, parquet: &Path) -> usize {
    let text = std::fs::read_to_string(csv).unwrap_or_else(|e| panic!("{}: {e}", csv.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let file = std::fs::File::open(parquet).unwrap_or_else(|e| panic!("{}: {e}", parquet.display()));
    let reader = SerializedFileReader::new(file).expect("a Parquet file");
    let schema = reader.metadata().file_metadata().schema_descr();
    let names: Vec<String> = schema.columns().iter().map(|c| c.name().to_string()).collect();
    assert_eq!(names, header, "{}: the columns of {}", parquet.display(), csv.display());
    let mut rows = 0;
    for (line, row) in lines.zip(reader.get_row_iter(None).expect("rows")) {
        let row = row.expect("a row");
        let cells: Vec<&str> = line.split(',').collect();
        for ((cell, (name, field)), k) in cells.iter().zip(row.get_column_iter()).zip(0..) {
            assert!(
                same(cell, field),
                "{} row {rows} column {k} ({name}): CSV {cell:?}, Parquet {field:?}",
                parquet.display()
            );
        }
        assert_eq!(cells.len(), row.len());
        rows += 1;
    }
    let counted = reader.metadata().file_metadata().num_rows() as usize;
    assert_eq!(counted, text.lines().count() - 1, "{}: rows", parquet.display());
    assert_eq!(rows, counted);
    rows
}

#[test]
fn parquet_views_hold_the_rows_of_the_csv_views() {
    let tmp = tempfile::tempdir().expect("tmp");
    let run = tmp.path().join("run");
    let helix = scenario("helix");
    let faults = ["--set", "scenario.duration=15", "--kill", "2@4", "--restart", "2@7"];
    let links = ["--set", "links.loss=\"bernoulli\"", "--set", "links.loss_p=0.2", "--thruster-fault", "3:1@5=off"];
    muv_into_ok([&["sim", helix.to_str().unwrap()][..], &faults, &links].concat(), &run);
    let out = tmp.path().join("parquet");
    let o = muv(["export".as_ref(), run.as_os_str(), "--parquet".as_ref(), out.as_os_str()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let views = ["states", "events", "follower-1", "follower-2", "follower-3", "follower-4", "thrusters"];
    for view in views {
        let rows = compare(&run.join(format!("{view}.csv")), &out.join(format!("{view}.parquet")));
        assert!(rows > 100, "{view}: {rows} rows");
    }
    // The killed follower's file has the gap; the age columns are there.
    let log =
        SerializedFileReader::new(std::fs::File::open(out.join("follower-2.parquet")).expect("file")).expect("read");
    assert!(log.metadata().file_metadata().schema_descr().columns().iter().any(|c| c.name().starts_with("age_s_")));
    // `--parquet` alone writes into the run directory.
    let o = muv(["export".as_ref(), run.as_os_str(), "--parquet".as_ref()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        compare(&run.join("events.csv"), &run.join("events.parquet")),
        compare(&run.join("events.csv"), &out.join("events.parquet"))
    );
}

#[test]
fn parquet_of_a_directory_that_is_not_a_run_is_refused_with_exit_2() {
    let tmp = tempfile::tempdir().expect("tmp");
    let o = muv(["export".as_ref(), tmp.path().as_os_str(), "--parquet".as_ref()]);
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::read_dir(tmp.path()).expect("dir").next().is_none(), "nothing written");
}
