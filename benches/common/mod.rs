//! What the benches share.

use muv::fleet::engine::{Divergence, Recorder, StateSample};
use muv::paper::control::FollowerSample;

/// Keeps a running sum of two values only, so that a bench measures the numerics, not the
/// memory, and the compiler cannot drop the work.
pub struct Discard(pub f64);

impl Recorder for Discard {
    type Error = Divergence;
    fn states(&mut self, states: &[StateSample]) -> Result<(), Divergence> {
        self.0 += states[1].eta[0];
        Ok(())
    }
    fn follower(&mut self, _index: usize, sample: &FollowerSample) -> Result<(), Divergence> {
        self.0 += sample.tau[0];
        Ok(())
    }
}
