//! `motor-phm token create|list|revoke`: token management on the database file (the server
//! may be running; SQLite serialises the writes). `create` prints the token once on stdout:
//! only its keyed hash is stored, so it cannot be shown again.

use crate::app::auth::{self, Role};
use crate::store::Store;
use anyhow::{Context, Result};
use clap::{Args, Subcommand};

/// `token` options.
#[derive(Debug, Args)]
pub struct TokenArgs {
    /// SQLite database URL (the server's `--database-url`).
    #[arg(
        long,
        env = "DATABASE_URL",
        default_value = "sqlite:motor-phm.db",
        global = true
    )]
    pub database_url: String,
    /// What to do.
    #[command(subcommand)]
    pub command: TokenCommand,
}

/// Token subcommands.
#[derive(Debug, Subcommand)]
pub enum TokenCommand {
    /// Create a token and print it (once).
    Create {
        /// Tenant the token acts for (1-64 of A-Z a-z 0-9 . _ -).
        #[arg(long)]
        tenant: String,
        /// `ingest` (create motors, upload cycles), `read` (motors, estimates, jobs, RUL),
        /// `plan` (read + prognoses, what-if, maintenance plans) or `admin` (everything).
        #[arg(long)]
        role: String,
        /// Free-text note (who or what uses the token).
        #[arg(long)]
        label: Option<String>,
    },
    /// List tokens (never their secrets): id, tenant, role, created, revoked, label.
    List,
    /// Revoke a token by id; it is refused from the next request on.
    Revoke {
        /// Token id (the number after `mphm_`).
        id: i64,
    },
}

/// Runs a `token` subcommand.
///
/// # Errors
/// A bad tenant or role, an unknown id, database errors.
pub fn run(args: TokenArgs) -> Result<()> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    runtime.block_on(async move {
        let store = Store::open(&args.database_url, 1)
            .await
            .with_context(|| format!("opening the database {}", args.database_url))?;
        let out = command(&store, args.command).await;
        store.close().await;
        out
    })
}

async fn command(store: &Store, cmd: TokenCommand) -> Result<()> {
    match cmd {
        TokenCommand::Create {
            tenant,
            role,
            label,
        } => {
            let role = Role::parse(&role).map_err(|e| anyhow::anyhow!("--role: {e}"))?;
            let t = auth::create_token(store, &tenant, role, label.as_deref())
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            eprintln!(
                "created token {} ({} of tenant {}); it is shown only now:",
                t.row.token_id,
                role.as_str(),
                t.row.tenant
            );
            println!("{}", t.token);
        }
        TokenCommand::List => {
            println!("id\ttenant\trole\tcreated_at\trevoked_at\tlabel");
            for t in store.list_tokens().await? {
                println!(
                    "{}\t{}\t{}\t{}\t{}\t{}",
                    t.token_id,
                    t.tenant,
                    t.role,
                    t.created_at,
                    t.revoked_at.as_deref().unwrap_or("-"),
                    t.label.as_deref().unwrap_or("")
                );
            }
        }
        TokenCommand::Revoke { id } => {
            if store.revoke_token(id).await? {
                eprintln!("revoked token {id}");
            } else if store.get_token(id).await?.is_some() {
                eprintln!("token {id} was already revoked");
            } else {
                anyhow::bail!("no token {id}");
            }
        }
    }
    Ok(())
}
