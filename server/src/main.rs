//! The `auxetic` binary.
fn main() {}
