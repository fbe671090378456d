//! End-to-end tests that start the real `auxetic` binary.
