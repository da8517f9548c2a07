//! What a run leaves: its directory and everything in it.
//!
//! - [`run_dir`]: the run directory, the one place that names its files.
//! - [`atomic`]: files written whole through a temporary renamed over them.
//! - [`record`]: the bincode recordings (the record) and the CSV views.
//! - [`digest`]: the recordings written as a run goes, and its views and report derived from
//!   them in one pass (memory that does not grow with the run).
//! - [`gather`]: what the launcher of `muv run` reads of the recordings (counts, stalls), streamed.
//! - [`report`]: `report.json` and the metrics it holds.
//! - [`comm`]: communication tables across runs (`muv comm`).
//! - [`mcap`]: the run as one MCAP file for Foxglove (`muv export --mcap`).
//! - [`parquet`]: the views as Parquet files (`muv export --parquet`).
//! - [`plot`]: the figures (of a run, and the trade-off figure of a sweep).
//! - [`table`]: the Markdown tables docs/results.md and the README publish, and what runs cost
//!   (`muv report --runtime`).
//!
//! This layer reads the fleet's types and never a process's: both runtimes hand it a
//! [`record::RunRecord`] and get the same files.

#![warn(missing_docs)]

pub mod atomic;
pub mod channels;
pub mod comm;
pub mod digest;
pub mod error;
pub mod gather;
pub mod mcap;
pub mod parquet;
pub mod plot;
pub mod progress;
pub mod record;
pub mod report;
pub mod room;
pub mod run_dir;
pub mod table;
