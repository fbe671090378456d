//! Wake-up fan-out: in-process through a tokio broadcast channel, across processes through
//! PostgreSQL LISTEN/NOTIFY. A wake-up is only a hint; readers always read the tables.

use std::time::Duration;

use tokio::sync::broadcast;

use crate::db::{Backend, Db};

/// What changed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Wake {
    /// The event log of this job grew.
    Job(String),
    /// A job was queued: idle workers should try to claim.
    Queued,
}

/// The process-wide broadcast of wake-ups.
#[derive(Clone, Debug)]
pub struct Hub {
    sender: broadcast::Sender<Wake>,
}

impl Default for Hub {
    fn default() -> Self {
        Self::new()
    }
}

impl Hub {
    pub fn new() -> Hub {
        Hub {
            sender: broadcast::channel(1024).0,
        }
    }

    pub fn subscribe(&self) -> broadcast::Receiver<Wake> {
        self.sender.subscribe()
    }

    pub fn wake(&self, wake: Wake) {
        // No subscribers is fine: nobody is waiting.
        let _ = self.sender.send(wake);
    }

    /// On PostgreSQL, forwards NOTIFYs from other processes into this hub, reconnecting on
    /// failure. SQLite has no cross-process notification; readers fall back to polling.
    pub fn spawn_listener(&self, db: &Db) {
        if db.backend != Backend::Postgres {
            return;
        }
        let hub = self.clone();
        let url = db.url.clone();
        tokio::spawn(async move {
            loop {
                match sqlx::postgres::PgListener::connect(&url).await {
                    Ok(mut listener) => {
                        if let Err(e) = listener
                            .listen_all(["auxetic_events", "auxetic_jobs"])
                            .await
                        {
                            tracing::warn!(error = %e, "LISTEN failed");
                        } else {
                            loop {
                                match listener.recv().await {
                                    Ok(n) if n.channel() == "auxetic_jobs" => {
                                        hub.wake(Wake::Queued)
                                    }
                                    Ok(n) => hub.wake(Wake::Job(n.payload().to_string())),
                                    Err(e) => {
                                        tracing::warn!(error = %e, "LISTEN connection lost");
                                        break;
                                    }
                                }
                            }
                        }
                    }
                    Err(e) => tracing::warn!(error = %e, "cannot open the LISTEN connection"),
                }
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        });
    }
}
