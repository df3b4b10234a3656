//! `heatflex accounts …` and `heatflex tokens …`: account and token management against the
//! database directly (an operator's tool on the machine that holds it, so it needs no token).

use clap::Subcommand;

use crate::service::ServiceError;
use crate::service::access::{
    accounts as all_accounts, create_account, create_token, revoke_token, tokens,
};
use crate::store::{DatabaseUrl, Store};

/// The database the command works on.
#[derive(Debug, clap::Args)]
pub struct DbArg {
    /// SQLite database file (created and migrated if missing) or postgres:// URL.
    #[arg(long, env = "HEATFLEX_DB", default_value = "heatflex.db")]
    db: DatabaseUrl,
}

#[derive(Debug, Subcommand)]
pub enum AccountsCommand {
    /// Create an aggregator account (1–64 of a-z, 0-9, `-`, `_`).
    Create {
        name: String,
        #[command(flatten)]
        db: DbArg,
    },
    /// List the accounts.
    List {
        #[command(flatten)]
        db: DbArg,
    },
}

#[derive(Debug, Subcommand)]
pub enum TokensCommand {
    /// Make an API token and print it once on standard output (only its SHA-256 is stored).
    Create {
        #[arg(long)]
        account: String,
        /// read, write, admin, metrics, operator or gateway.
        #[arg(long)]
        scope: String,
        /// The building a `gateway` token serves (only for that scope).
        #[arg(long)]
        building: Option<String>,
        /// What the token is for (shown in listings).
        #[arg(long, default_value = "")]
        label: String,
        #[command(flatten)]
        db: DbArg,
    },
    /// List tokens (never their secrets), revoked ones too.
    List {
        #[arg(long)]
        account: Option<String>,
        #[command(flatten)]
        db: DbArg,
    },
    /// Revoke a token by its id: calls with it get 401 from then on.
    Revoke {
        id: String,
        #[command(flatten)]
        db: DbArg,
    },
}

/// A service error as a CLI error naming the argument at fault.
fn cli_error(e: ServiceError) -> anyhow::Error {
    match e.field() {
        Some(field) => anyhow::anyhow!("{field}: {e}"),
        None => anyhow::anyhow!("{e}"),
    }
}

fn on_store<T>(
    db: &DbArg,
    work: impl AsyncFnOnce(&Store) -> anyhow::Result<T>,
) -> anyhow::Result<T> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async {
        let store = Store::open(&db.db)
            .await
            .map_err(|e| anyhow::anyhow!("database {}: {e}", db.db))?;
        let out = work(&store).await;
        store.close().await;
        out
    })
}

/// `heatflex migrate`: opening the store applies what is missing.
pub fn migrate(db: DbArg) -> anyhow::Result<()> {
    on_store(&db, async |store| {
        let (version, applied) = store.schema_version().await?;
        eprintln!(
            "{}: schema at version {version} ({applied} migrations applied)",
            db.db
        );
        Ok(())
    })
}

pub fn accounts(command: AccountsCommand) -> anyhow::Result<()> {
    match command {
        AccountsCommand::Create { name, db } => on_store(&db, async |store| {
            let owner = create_account(store, &name).await.map_err(cli_error)?;
            eprintln!("created account `{owner}`");
            Ok(())
        }),
        AccountsCommand::List { db } => on_store(&db, async |store| {
            for (name, created_at) in all_accounts(store).await.map_err(cli_error)? {
                println!("{name}\t{created_at}");
            }
            Ok(())
        }),
    }
}

pub fn tokens_command(command: TokensCommand) -> anyhow::Result<()> {
    match command {
        TokensCommand::Create {
            account,
            scope,
            label,
            building,
            db,
        } => on_store(&db, async |store| {
            let (token, secret) =
                create_token(store, &account, &scope, &label, building.as_deref())
                    .await
                    .map_err(cli_error)?;
            println!("{}", secret.reveal());
            let bound = token
                .building
                .as_deref()
                .map(|b| format!(", building {b}"))
                .unwrap_or_default();
            eprintln!(
                "token {} (account `{}`, scope {}{bound}): shown once, keep it secret",
                token.id, token.account, token.scope
            );
            Ok(())
        }),
        TokensCommand::List { account, db } => on_store(&db, async |store| {
            println!("id\taccount\tscope\tbuilding\tcreated_at\trevoked_at\tlabel");
            for t in tokens(store, account.as_deref()).await.map_err(cli_error)? {
                println!(
                    "{}\t{}\t{}\t{}\t{}\t{}\t{}",
                    t.id,
                    t.account,
                    t.scope,
                    t.building.as_deref().unwrap_or("-"),
                    t.created_at,
                    t.revoked_at.as_deref().unwrap_or("-"),
                    t.label
                );
            }
            Ok(())
        }),
        TokensCommand::Revoke { id, db } => on_store(&db, async |store| {
            revoke_token(store, &id).await.map_err(cli_error)?;
            eprintln!("revoked token {id}");
            Ok(())
        }),
    }
}
