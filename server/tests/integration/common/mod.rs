//! Shared helpers of the server's integration tests: migrated databases for both backends.
//! (The real binary as a child process, and the test meshes, are the `e2e` crate's.)

#![allow(dead_code)]

use server::db::Db;

/// A migrated SQLite database in its own temporary directory.
pub async fn sqlite_db() -> (Db, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let db = Db::connect(&format!(
        "sqlite://{}?mode=rwc",
        dir.path().join("test.db").display()
    ))
    .await
    .unwrap();
    db.migrate().await.unwrap();
    (db, dir)
}

/// The PostgreSQL URL of the test server. Unset: outside CI the PostgreSQL half is skipped with a
/// message; in CI (env `CI` set) it fails, so CI never silently skips it.
pub fn postgres_url() -> Option<String> {
    match std::env::var("AUXETIC_TEST_POSTGRES_URL") {
        Ok(url) if !url.is_empty() => Some(url),
        _ => {
            assert!(
                std::env::var_os("CI").is_none(),
                "AUXETIC_TEST_POSTGRES_URL must be set in CI (for example postgres://postgres@127.0.0.1:5432/test)"
            );
            eprintln!(
                "AUXETIC_TEST_POSTGRES_URL is unset: skipping the PostgreSQL half outside CI"
            );
            None
        }
    }
}

/// A URL to a fresh schema of the test PostgreSQL server (tests run in parallel, one schema each).
pub async fn postgres_schema_url() -> Option<String> {
    let base = postgres_url()?;
    let schema = format!("t_{}", uuid::Uuid::now_v7().simple());
    let admin = Db::connect(&base)
        .await
        .expect("cannot reach the test PostgreSQL server");
    sqlx::query(sqlx::AssertSqlSafe(format!("CREATE SCHEMA {schema}")))
        .execute(&admin.pool)
        .await
        .unwrap();
    admin.pool.close().await;
    let separator = if base.contains('?') { '&' } else { '?' };
    Some(format!(
        "{base}{separator}options=-c%20search_path%3D{schema}"
    ))
}

/// A migrated PostgreSQL database in a fresh schema.
pub async fn postgres_db() -> Option<Db> {
    let url = postgres_schema_url().await?;
    let db = Db::connect(&url).await.unwrap();
    db.migrate().await.unwrap();
    Some(db)
}

/// Runs each behaviour that starts the server on a database URL (`None`: SQLite in its data
/// dir) against both backends: `test_name => behaviour(leading arguments)`, the URL last.
macro_rules! both_databases {
    ($($name:ident => $run:ident($($arg:expr),*));* $(;)?) => {$(
        mod $name {
            use super::*;
            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn sqlite() {
                $run($($arg,)* None).await;
            }
            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn postgres() {
                if let Some(url) = crate::common::postgres_schema_url().await {
                    $run($($arg,)* Some(&url)).await;
                }
            }
        }
    )*};
}

/// Runs each behaviour against both backends.
macro_rules! both_backends {
    ($($name:ident),* $(,)?) => {$(
        mod $name {
            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn sqlite() {
                let (db, _dir) = crate::common::sqlite_db().await;
                super::$name(db).await;
            }
            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn postgres() {
                if let Some(db) = crate::common::postgres_db().await {
                    super::$name(db).await;
                }
            }
        }
    )*};
}
