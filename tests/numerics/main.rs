//! Tests of the library without processes: the vehicle model and the paper's numerics, the
//! bounds of the proofs, the golden reference, the scenario files, the recordings, and the layers
//! of the source tree.

mod bounds;
#[path = "../common/mod.rs"]
mod common;
mod golden;
mod layers;
mod links;
mod medium;
mod model;
mod record;
mod scenarios;
