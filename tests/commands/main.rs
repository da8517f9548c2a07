//! Tests of the one-process commands as a user runs them: `muv sim`, `muv sweep`, `muv plot`,
//! `muv gen`, `muv comm`, `muv report` (`--runtime` included), the links' outputs, the fault
//! plan in the one-process engine, and every kind of bad input.

mod cli;
mod comm;
#[path = "../common/mod.rs"]
mod common;
mod export;
mod fault_plan;
mod generate;
mod links;
mod parquet;
mod plot;
mod recording;
mod replay;
mod roles;
mod runtime_report;
mod streaming;
mod sweep;
mod thruster_faults;
