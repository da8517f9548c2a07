//! The payloads of a run's services, one file each: `#[repr(C)]`, no hidden padding (explicit
//! `_pad` fields, always 0), versioned by their iceoryx2 type name (`muv::State/v1`, …) so that
//! processes of different layouts refuse to share a service. Their sizes are asserted at compile
//! time.

mod control;
mod delivery;
mod diagnosis;
mod state;
mod step_done;
mod thrust;

pub use control::{ControlKind, ControlMsg};
pub use delivery::DeliveryMsg;
pub use diagnosis::DiagnosisMsg;
pub use state::StateMsg;
pub use step_done::{HELLO_STEP, PROTOCOL_VERSION, StepDoneMsg};
pub use thrust::ThrustMsg;
