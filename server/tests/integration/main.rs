//! The server's integration tests, one module per area, linked as one binary (linking is what costs on two cores).

mod cluster;
mod common;
mod queue;
