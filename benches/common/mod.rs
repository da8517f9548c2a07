//! What the benches share.

use muv::fleet::engine::{Recorder, StateSample};
use muv::paper::control::FollowerSample;

/// Keeps a running sum of two values only, so that a bench measures the numerics, not the
/// memory, and the compiler cannot drop the work.
pub struct Discard(pub f64);

impl Recorder for Discard {
    fn states(&mut self, states: &[StateSample]) {
        self.0 += states[1].eta[0];
    }
    fn follower(&mut self, _index: usize, sample: &FollowerSample) {
        self.0 += sample.tau[0];
    }
}
