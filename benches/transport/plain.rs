//! Payloads as bytes, for the socket transport: sound only for plain old data.
//!
//! [`bytes_of`] and [`from_bytes`] take a [`Plain`] type, and `Plain` is sealed: it is
//! implemented here for `u32`, `u64`, `f64`, arrays of them, and the three `muv::ipc`
//! payloads the bench sends, each through [`plain_struct!`], which proves at compile time
//! that the struct has no padding (its fields' sizes add up to its size, and the field list is
//! complete), and that every field is itself `Plain`. So every byte of a value is initialised
//! (reading it as `u8` is defined) and every bit pattern is a valid value (reading one back
//! from a socket is defined). `bytemuck::Pod` would say the same, but the payloads are the
//! library's types and the orphan rule forbids implementing a foreign trait for them here.

use std::mem::size_of;

mod sealed {
    pub trait Sealed {}
}

/// Plain old data: no padding byte, and every bit pattern is a valid value.
///
/// # Safety
///
/// Implemented only in this module: for integers and floats, arrays of `Plain`, and through
/// [`plain_struct!`] for structs it checks.
pub unsafe trait Plain: Copy + sealed::Sealed + 'static {}

macro_rules! plain_scalar {
    ($($t:ty),+) => {$(
        impl sealed::Sealed for $t {}
        // SAFETY: integers and floats have no padding, and every bit pattern is one of them.
        unsafe impl Plain for $t {}
    )+};
}
plain_scalar!(u32, u64, f64);

impl<T: Plain, const N: usize> sealed::Sealed for [T; N] {}
// SAFETY: an array is its elements back to back (its size is N·size_of::<T>(): no padding
// between or after them), so it is plain if they are.
unsafe impl<T: Plain, const N: usize> Plain for [T; N] {}

/// The size of the field `field` picks, which must itself be `Plain`.
const fn field_size<T, F: Plain>(_field: fn(&T) -> &F) -> usize {
    size_of::<F>()
}

/// `plain_struct!(Type { field, … })` makes `Type` [`Plain`] after checking, at compile time,
/// that the fields listed are all its fields (an exhaustive pattern), that each is `Plain`,
/// and that their sizes add up to the size of `Type`, i.e. that it has no padding.
macro_rules! plain_struct {
    ($t:ident { $($f:ident),+ $(,)? }) => {
        impl sealed::Sealed for $t {}
        // SAFETY: checked just below: every field is Plain and there is no padding byte.
        unsafe impl Plain for $t {}
        const _: () = {
            #[allow(dead_code)]
            fn every_field_listed(v: $t) {
                let $t { $($f: _),+ } = v;
            }
            assert!(
                size_of::<$t>() == 0 $(+ field_size(|v: &$t| &v.$f))+,
                concat!(stringify!($t), " has padding")
            );
        };
    };
}

use muv::ipc::{StateMsg, StepDoneMsg, ThrustMsg};
plain_struct!(StateMsg { step, t, id, alive, eta, nu, eta_dot });
plain_struct!(ThrustMsg { step, t, id, _pad, seq, tau, thrust });
plain_struct!(StepDoneMsg { step, id, events, diverged, protocol });

/// The bytes of `v`.
pub fn bytes_of<T: Plain>(v: &T) -> &[u8] {
    // SAFETY: T is Plain, so all size_of::<T>() bytes of `v` are initialised; the slice
    // borrows `v`, so it cannot outlive it.
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), size_of::<T>()) }
}

/// A `T` read back from exactly `size_of::<T>()` bytes.
pub fn from_bytes<T: Plain>(b: &[u8]) -> T {
    assert_eq!(b.len(), size_of::<T>(), "{} bytes for a {}-byte value", b.len(), size_of::<T>());
    // SAFETY: the length was checked, T is Plain (every bit pattern is a valid T), and
    // read_unaligned does not need the buffer to be aligned for T.
    unsafe { std::ptr::read_unaligned(b.as_ptr().cast::<T>()) }
}
