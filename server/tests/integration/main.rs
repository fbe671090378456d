//! The server's integration tests, one module per area, linked as one binary (linking is what costs on two cores).

mod cli;
#[macro_use]
mod common;
mod cluster;
mod faults;
mod load;
mod migrations;
mod queue;
mod report_schema;
mod submission;
