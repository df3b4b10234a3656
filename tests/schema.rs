//! The two migration sets are kept in step: after migrating, SQLite and PostgreSQL have the same
//! migration versions, tables, columns (by kind of type and nullability) and named indexes. Runs
//! on both backends whatever `HEATFLEX_TEST_DB` says (PostgreSQL: the test cluster, `common::db`).

use std::collections::BTreeSet;

use heatflex::store::{DatabaseUrl, Store};
use sqlx::Row;

mod common;

/// (table, column, kind, not null) with the kinds of both backends named alike.
type Columns = BTreeSet<(String, String, String, bool)>;

fn kind(declared: &str) -> String {
    match declared.to_ascii_lowercase().as_str() {
        "text" => "text",
        "integer" | "bigint" => "integer",
        "real" | "double precision" => "real",
        "blob" | "bytea" => "blob",
        other => panic!("a column type neither backend should have: {other}"),
    }
    .to_owned()
}

async fn migrated(url: &DatabaseUrl) -> sqlx::AnyPool {
    Store::open(url).await.unwrap().close().await;
    common::raw_pool(url).await
}

async fn strings(pool: &sqlx::AnyPool, sql: &str) -> BTreeSet<String> {
    sqlx::query_scalar::<_, String>(sql)
        .fetch_all(pool)
        .await
        .unwrap()
        .into_iter()
        .collect()
}

async fn columns(pool: &sqlx::AnyPool, sql: &str) -> Columns {
    sqlx::query(sql)
        .fetch_all(pool)
        .await
        .unwrap()
        .iter()
        .map(|r| {
            (
                r.get::<String, _>(0),
                r.get::<String, _>(1),
                kind(&r.get::<String, _>(2)),
                r.get::<i64, _>(3) != 0,
            )
        })
        .collect()
}

fn migration_files(backend: &str) -> BTreeSet<String> {
    std::fs::read_dir(common::root().join("migrations").join(backend))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect()
}

#[tokio::test]
async fn sqlite_and_postgres_schemas_are_the_same() {
    assert_eq!(
        migration_files("sqlite"),
        migration_files("postgres"),
        "each migration exists for both backends under the same version and name"
    );
    let dir = tempfile::tempdir().unwrap();
    let sqlite = migrated(&DatabaseUrl::sqlite(dir.path().join("h.db"))).await;
    let postgres = migrated(&common::db::postgres_database("schema_compare")).await;

    let applied = "SELECT CAST(version AS TEXT) FROM _sqlx_migrations WHERE success";
    let versions = strings(&sqlite, applied).await;
    assert_eq!(versions.len(), migration_files("sqlite").len());
    assert_eq!(versions, strings(&postgres, applied).await);

    let sqlite_columns = columns(
        &sqlite,
        "SELECT m.name, p.name, p.type, CAST(p.\"notnull\" OR p.pk > 0 AS INTEGER)
         FROM sqlite_master m JOIN pragma_table_info(m.name) p
         WHERE m.type = 'table' AND m.name NOT LIKE 'sqlite_%' AND m.name <> '_sqlx_migrations'",
    )
    .await;
    let postgres_columns = columns(
        &postgres,
        "SELECT table_name::text, column_name::text, data_type::text,
                CAST(CASE WHEN is_nullable = 'NO' THEN 1 ELSE 0 END AS BIGINT)
         FROM information_schema.columns
         WHERE table_schema = current_schema() AND table_name <> '_sqlx_migrations'",
    )
    .await;
    let only_sqlite: Vec<_> = sqlite_columns.difference(&postgres_columns).collect();
    let only_postgres: Vec<_> = postgres_columns.difference(&sqlite_columns).collect();
    assert!(
        only_sqlite.is_empty() && only_postgres.is_empty(),
        "columns only on SQLite: {only_sqlite:?}; only on PostgreSQL: {only_postgres:?}"
    );
    assert!(sqlite_columns.len() > 50, "{}", sqlite_columns.len());

    // Indexes made by CREATE INDEX (not those behind keys, which each backend names its own way).
    let sqlite_indexes = strings(
        &sqlite,
        "SELECT name FROM sqlite_master WHERE type = 'index' AND sql IS NOT NULL",
    )
    .await;
    let postgres_indexes = strings(
        &postgres,
        "SELECT indexname::text FROM pg_indexes i WHERE schemaname = current_schema()
           AND NOT EXISTS (SELECT 1 FROM pg_constraint c WHERE c.conname = i.indexname)",
    )
    .await;
    assert_eq!(sqlite_indexes, postgres_indexes);
    assert!(sqlite_indexes.contains("uftp_messages_outbox"));
}

#[test]
fn migrate_brings_a_new_database_up_to_date_and_names_a_bad_one() {
    let url = common::db::postgres_database(&format!("migrate_{}", uuid::Uuid::new_v4().simple()));
    let run = |db: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_heatflex"))
            .args(["migrate", "--db", db])
            .output()
            .unwrap()
    };
    let out = run(&common::db::db_arg(&url));
    let said = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{said}");
    let files = migration_files("postgres").len();
    assert!(
        said.contains(&format!("({files} migrations applied)")),
        "{said}"
    );
    // Again: nothing to do, the same version.
    let again = run(&common::db::db_arg(&url));
    assert_eq!(String::from_utf8_lossy(&again.stderr), said);

    let out = run("mysql://somewhere/db");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("mysql://"));
    // A refused connection is told as such, its password never shown.
    let port = common::free_port();
    let out = run(&format!("postgres://heatflex:s3cret@127.0.0.1:{port}/db"));
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        said.contains("Connection refused") && !said.contains("s3cret"),
        "{said}"
    );
}
