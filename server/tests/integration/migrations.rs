//! The SQLite and PostgreSQL migrations stay in step: the same versions, the same tables and columns.

use std::collections::BTreeMap;
use std::path::Path;

use sqlx::Row;

use crate::common;

/// Table name to its columns, each with whether it may hold NULL.
type Schema = BTreeMap<String, BTreeMap<String, bool>>;

fn migration_files(backend: &str) -> Vec<String> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../migrations")
        .join(backend);
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", dir.display()))
        .map(|entry| entry.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|name| name.ends_with(".sql"))
        .collect();
    names.sort();
    names
}

#[test]
fn both_backends_have_the_same_migration_versions() {
    let sqlite = migration_files("sqlite");
    let postgres = migration_files("postgres");
    assert!(!sqlite.is_empty(), "no SQLite migrations found");
    assert_eq!(
        sqlite, postgres,
        "migrations/sqlite and migrations/postgres must hold the same files"
    );
}

async fn sqlite_schema() -> Schema {
    let (db, _dir) = common::sqlite_db().await;
    let tables: Vec<String> = sqlx::query_scalar(
        "SELECT name FROM sqlite_master WHERE type = 'table' \
         AND name NOT LIKE 'sqlite_%' AND name <> '_sqlx_migrations' ORDER BY name",
    )
    .fetch_all(&db.pool)
    .await
    .unwrap();
    let mut schema = Schema::new();
    for table in tables {
        let rows = sqlx::query("SELECT name, \"notnull\", pk FROM pragma_table_info(?)")
            .bind(&table)
            .fetch_all(&db.pool)
            .await
            .unwrap();
        // SQLite lets a non-integer primary key column hold NULL unless declared NOT NULL;
        // PostgreSQL never does. Both schemas declare keys as keys, so a key counts as NOT NULL.
        let columns = rows
            .iter()
            .map(|row| {
                let not_null: i64 = row.get("notnull");
                let pk: i64 = row.get("pk");
                (row.get::<String, _>("name"), not_null == 0 && pk == 0)
            })
            .collect();
        schema.insert(table, columns);
    }
    schema
}

async fn postgres_schema() -> Option<Schema> {
    let db = common::postgres_db().await?;
    let rows = sqlx::query(
        "SELECT table_name::text AS table_name, column_name::text AS column_name, \
         is_nullable::text AS is_nullable FROM information_schema.columns \
         WHERE table_schema = current_schema() AND table_name <> '_sqlx_migrations'",
    )
    .fetch_all(&db.pool)
    .await
    .unwrap();
    let mut schema = Schema::new();
    for row in rows {
        let table: String = row.get("table_name");
        let column: String = row.get("column_name");
        let nullable: String = row.get("is_nullable");
        schema
            .entry(table)
            .or_default()
            .insert(column, nullable == "YES");
    }
    Some(schema)
}

#[tokio::test]
async fn both_backends_create_the_same_tables_and_columns() {
    let sqlite = sqlite_schema().await;
    assert!(
        sqlite.contains_key("jobs"),
        "the SQLite schema has no jobs table"
    );
    let Some(postgres) = postgres_schema().await else {
        return;
    };
    assert_eq!(
        sqlite.keys().collect::<Vec<_>>(),
        postgres.keys().collect::<Vec<_>>(),
        "the two backends create different tables"
    );
    for (table, columns) in &sqlite {
        assert_eq!(
            columns, &postgres[table],
            "table {table}: columns (name -> nullable) differ between SQLite and PostgreSQL"
        );
    }
}
