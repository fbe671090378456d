//! Wire types of the design service and a typed HTTP client.
