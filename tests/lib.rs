//! Helpers live in the test binary; this library is empty so the crate has a target.
