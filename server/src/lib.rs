//! The design service: HTTP API, durable job queue, workers, artifact storage and progress streaming.

pub mod db;
pub mod error;
pub mod http;
pub mod hub;
pub mod metrics;
pub mod params;
pub mod queue;
pub mod retry;
pub mod storage;
pub mod store;
pub mod views;
pub mod webhook_url;
pub mod webhooks;
pub mod worker;
