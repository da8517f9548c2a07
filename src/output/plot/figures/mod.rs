//! One function per figure, grouped as the paper groups them; [`super::Fig`] says which
//! figure is which file.

pub(super) mod errors;
pub(super) mod events;
pub(super) mod links;
pub mod loss;
pub(super) mod medium;
pub mod replay;
pub(super) mod thrusters;
pub mod tradeoff;
pub(super) mod trajectory;
