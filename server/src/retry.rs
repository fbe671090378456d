//! Retry delays: one exponential backoff for job attempts and webhook deliveries alike.

/// Retry delay after `attempt` failed: exponential from `base_ms`, capped at ten minutes.
pub fn backoff_ms(attempt: i64, base_ms: i64) -> i64 {
    let exponent = attempt.clamp(1, 20) - 1;
    base_ms.saturating_mul(1i64 << exponent).min(600_000)
}
