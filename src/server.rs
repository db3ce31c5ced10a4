//! Configuration, startup and graceful shutdown of both listeners.
//!
//! [`spawn`] opens the database (creating it if missing; WAL, busy timeout, foreign keys),
//! runs the embedded migrations, re-queues interrupted jobs, binds the REST and gRPC
//! listeners and returns their bound addresses and a shutdown handle; [`serve`] is `spawn`
//! plus waiting for SIGINT/SIGTERM. Shutdown stops accepting connections, lets in-flight
//! requests (uploads included) finish, stops running fits (they go back to the queue and
//! rerun at the next start) and closes the database.

use crate::app::auth::{self, AuthMode, Authenticator, RateLimit, Role};
use crate::app::{App, AppConfig};
use crate::grpc::{MotorPhmServer, MotorPhmService, pb};
use crate::http::auth::BrowserPolicy;
use crate::http::{HttpLimits, RestSecurity, router};
use crate::store::{Durability, Store, StoreOptions};
use anyhow::Context;
use std::net::SocketAddr;
use std::time::Duration;
use tokio::net::TcpListener;
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

/// Format of the server's log lines.
#[derive(clap::ValueEnum, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LogFormat {
    /// Human-readable lines; ANSI colours only when stdout is a terminal.
    #[default]
    Text,
    /// One JSON object per line (for log shippers).
    Json,
}

/// `motor-phm serve` options. Every flag has an environment variable.
#[derive(clap::Args, Clone, Debug)]
pub struct ServeArgs {
    /// REST listen address.
    #[arg(long, env = "HTTP_ADDR", default_value = "127.0.0.1:8080")]
    pub http_addr: SocketAddr,
    /// gRPC listen address.
    #[arg(long, env = "GRPC_ADDR", default_value = "127.0.0.1:50051")]
    pub grpc_addr: SocketAddr,
    /// Database URL: `sqlite:PATH` (the file is created if missing) or
    /// `postgres://USER@HOST:PORT/DB` (several replicas may share one PostgreSQL database).
    #[arg(long, env = "DATABASE_URL", default_value = "sqlite:motor-phm.db")]
    pub database_url: String,
    /// PostgreSQL only: this replica's name in the job table. A replica restarted under the
    /// same name takes back the jobs it was running at once; default: a random name per
    /// process (its jobs are taken over when their lease expires).
    #[arg(long, env = "REPLICA_ID")]
    pub replica_id: Option<String>,
    /// PostgreSQL only: lease of a running job (s). The replica renews it every third of
    /// this while the fit runs; a job whose replica died is re-queued after it expires.
    #[arg(long, env = "JOB_LEASE_SECS", default_value_t = 30.0)]
    pub job_lease_secs: f64,
    /// Database connections in the pool.
    #[arg(long, env = "DB_MAX_CONNECTIONS", default_value_t = 8)]
    pub db_max_connections: u32,
    /// What an acknowledged write survives. `normal`: a crash or kill of the process (WAL,
    /// synchronous=NORMAL; a power cut may lose the last commits). `full`: also a power cut
    /// or kernel crash (synchronous=FULL, an fsync per commit; concurrent uploads share one
    /// commit).
    #[arg(long, env = "DURABILITY", value_enum, default_value_t = Durability::Normal)]
    pub durability: Durability,
    /// Prognosis jobs running at once.
    #[arg(long, env = "MAX_CONCURRENT_JOBS", default_value_t = 2)]
    pub workers: usize,
    /// Queued jobs accepted before `POST …/prognoses` answers 503 Busy.
    #[arg(long, env = "JOB_QUEUE_CAPACITY", default_value_t = 64)]
    pub queue_capacity: u32,
    /// Largest REST request body (bytes); larger bodies get 413.
    #[arg(long, env = "BODY_LIMIT_BYTES", default_value_t = 16 * 1024 * 1024)]
    pub body_limit: usize,
    /// Largest gRPC message, decoded or encoded (bytes).
    #[arg(long, env = "GRPC_MAX_MESSAGE_BYTES", default_value_t = 16 * 1024 * 1024)]
    pub grpc_max_message: usize,
    /// Cycles in one batch upload (CSV, JSON array or gRPC stream).
    #[arg(long, env = "MAX_CYCLES_PER_UPLOAD", default_value_t = 10_000)]
    pub max_cycles_per_upload: usize,
    /// Samples in one cycle: of an uploaded cycle, and of the cycle a motor document declares
    /// (cycle.duration / cycle.dt).
    #[arg(long, env = "MAX_SAMPLES_PER_CYCLE", default_value_t = 1_000_000)]
    pub max_samples_per_cycle: usize,
    /// Work of one prognosis job or live-filter step, in sample-steps: posterior samples (or
    /// particles) × samples per cycle of the motor; larger requests get 413.
    #[arg(long, env = "MAX_JOB_WORK", default_value_t = 200_000_000)]
    pub max_job_work: u64,
    /// Wall-time limit of one job attempt (s, fractions allowed, at least 0.001); a fit that
    /// runs longer fails with the reason.
    #[arg(long, env = "JOB_TIMEOUT_SECS", default_value_t = 600.0)]
    pub job_timeout_secs: f64,
    /// Attempts of a job whose worker process dies while running it (crash, kill); then the
    /// job fails with the reason instead of being re-queued.
    #[arg(long, env = "JOB_MAX_ATTEMPTS", default_value_t = 5)]
    pub job_max_attempts: u32,
    /// Longest REST request (s); over it: 408 with a JSON body.
    #[arg(long, env = "REQUEST_TIMEOUT_SECS", default_value_t = 120)]
    pub request_timeout_secs: u64,
    /// Longest wait for a REST request's body (s); a client that sends it slower gets 408.
    #[arg(long, env = "BODY_READ_TIMEOUT_SECS", default_value_t = 30)]
    pub body_read_timeout_secs: u64,
    /// How long a REST connection may wait for a complete request header (s): covers idle
    /// keep-alive connections and clients that drip header bytes (slowloris); then it is
    /// closed. HTTP/2 connections are pinged at this interval and closed when a ping is not
    /// answered within it.
    #[arg(long, env = "HEADER_READ_TIMEOUT_SECS", default_value_t = 10)]
    pub header_read_timeout_secs: u64,
    /// Open REST connections at most; further connections wait in the listen backlog until
    /// one closes.
    #[arg(long, env = "MAX_CONNECTIONS", default_value_t = 512)]
    pub max_connections: usize,
    /// How long shutdown waits for running jobs to stop (s).
    #[arg(long, env = "SHUTDOWN_GRACE_SECS", default_value_t = 10)]
    pub shutdown_grace_secs: u64,
    /// Serve without authentication: every caller is the admin of the default tenant.
    /// Refused unless both listeners are on loopback; prints a warning. For demos and tests.
    #[arg(long, env = "INSECURE_NO_AUTH")]
    pub insecure_no_auth: bool,
    /// Log lines as `text` (ANSI colours only on a terminal) or `json` (one object per line).
    #[arg(long, env = "LOG_FORMAT", value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
    /// Sustained requests per second allowed to one token (0: no limit); over it: 429 with
    /// Retry-After (gRPC RESOURCE_EXHAUSTED with RetryInfo).
    #[arg(long, env = "RATE_LIMIT_PER_SECOND", default_value_t = 200)]
    pub rate_limit_per_second: u32,
    /// Requests one token may send at once after an idle spell (the bucket size).
    #[arg(long, env = "RATE_LIMIT_BURST", default_value_t = 400)]
    pub rate_limit_burst: u32,
    /// Origin (`scheme://host:port`) whose browser pages may call the REST API; repeat or
    /// separate with commas. Requests with any other foreign `Origin` are refused (403).
    #[arg(long = "cors-origin", env = "CORS_ORIGINS", value_delimiter = ',')]
    pub cors_origins: Vec<String>,
    /// Host name accepted in the `Host` header (repeat or comma-separate). On a loopback
    /// REST address the default is localhost, 127.0.0.1 and [::1], and any other Host is
    /// refused (403: DNS rebinding); elsewhere the default is any Host.
    #[arg(long = "allowed-host", env = "ALLOWED_HOSTS", value_delimiter = ',')]
    pub allowed_hosts: Vec<String>,
}

impl ServeArgs {
    /// Defaults with the given database, both listeners on 127.0.0.1 port 0 (for tests).
    pub fn ephemeral(database_url: impl Into<String>) -> Self {
        Self {
            http_addr: SocketAddr::from(([127, 0, 0, 1], 0)),
            grpc_addr: SocketAddr::from(([127, 0, 0, 1], 0)),
            database_url: database_url.into(),
            replica_id: None,
            job_lease_secs: 30.0,
            db_max_connections: 8,
            durability: Durability::Normal,
            workers: 2,
            queue_capacity: 64,
            body_limit: 16 * 1024 * 1024,
            grpc_max_message: 16 * 1024 * 1024,
            max_cycles_per_upload: 10_000,
            max_samples_per_cycle: 1_000_000,
            max_job_work: 200_000_000,
            job_timeout_secs: 600.0,
            job_max_attempts: 5,
            request_timeout_secs: 120,
            body_read_timeout_secs: 30,
            header_read_timeout_secs: 10,
            max_connections: 512,
            shutdown_grace_secs: 10,
            insecure_no_auth: false,
            log_format: LogFormat::Text,
            rate_limit_per_second: 200,
            rate_limit_burst: 400,
            cors_origins: Vec::new(),
            allowed_hosts: Vec::new(),
        }
    }

    fn rate_limit(&self) -> Option<RateLimit> {
        Some(RateLimit {
            per_second: std::num::NonZeroU32::new(self.rate_limit_per_second)?,
            burst: std::num::NonZeroU32::new(self.rate_limit_burst.max(1))?,
        })
    }

    fn browser_policy(&self) -> BrowserPolicy {
        let allowed_hosts = if !self.allowed_hosts.is_empty() {
            self.allowed_hosts.clone()
        } else if self.http_addr.ip().is_loopback() {
            vec!["localhost".into(), "127.0.0.1".into(), "[::1]".into()]
        } else {
            Vec::new()
        };
        BrowserPolicy {
            cors_origins: self.cors_origins.clone(),
            allowed_hosts,
        }
    }
}

/// A running server.
pub struct RunningServer {
    /// Bound REST address.
    pub http_addr: SocketAddr,
    /// Bound gRPC address.
    pub grpc_addr: SocketAddr,
    /// The admin token created on a first start (no token in the database yet), also
    /// printed once on stdout; `None` on later starts and with `--insecure-no-auth`.
    pub first_admin_token: Option<String>,
    token: CancellationToken,
    task: JoinHandle<anyhow::Result<()>>,
}

impl RunningServer {
    /// A token whose cancellation shuts the server down.
    pub fn shutdown_token(&self) -> CancellationToken {
        self.token.clone()
    }

    /// Shuts down gracefully and waits until it is done.
    ///
    /// # Errors
    /// A listener failed.
    pub async fn shutdown(self) -> anyhow::Result<()> {
        self.token.cancel();
        self.wait().await
    }

    /// Waits until the server stops (after its token is cancelled).
    ///
    /// # Errors
    /// A listener failed.
    pub async fn wait(self) -> anyhow::Result<()> {
        self.task.await.context("server task panicked")?
    }
}

/// Starts both listeners and the job runner; returns once they are bound.
///
/// # Errors
/// The database cannot be opened or migrated, or an address cannot be bound.
pub async fn spawn(args: ServeArgs) -> anyhow::Result<RunningServer> {
    if args.insecure_no_auth
        && !(args.http_addr.ip().is_loopback() && args.grpc_addr.ip().is_loopback())
    {
        anyhow::bail!(
            "--insecure-no-auth is only allowed when both listeners are on loopback (REST {}, gRPC {})",
            args.http_addr,
            args.grpc_addr
        );
    }
    let store_options = StoreOptions {
        max_connections: args.db_max_connections,
        durability: args.durability,
        replica_id: args.replica_id.clone(),
        job_lease: Duration::try_from_secs_f64(args.job_lease_secs.max(0.1))
            .unwrap_or(Duration::from_secs(30)),
    };
    let store = Store::connect(&args.database_url, &store_options)
        .await
        .with_context(|| format!("opening the database {}", args.database_url))?;
    let config = AppConfig {
        workers: args.workers.max(1),
        queue_capacity: args.queue_capacity,
        max_cycles_per_upload: args.max_cycles_per_upload,
        max_samples_per_cycle: args.max_samples_per_cycle,
        max_job_work: args.max_job_work,
        job_timeout: Duration::try_from_secs_f64(args.job_timeout_secs.max(0.001))
            .unwrap_or(Duration::MAX),
        job_max_attempts: args.job_max_attempts.max(1),
    };
    let app = App::new(store.clone(), config);
    app.start().await.context("recovering jobs")?;

    let mode = if args.insecure_no_auth {
        eprintln!(
            "WARNING: --insecure-no-auth: no authentication; every caller is the admin of tenant {:?}",
            auth::DEFAULT_TENANT
        );
        tracing::warn!("serving without authentication (--insecure-no-auth)");
        AuthMode::Disabled
    } else {
        AuthMode::Tokens
    };
    let authenticator = Authenticator::new(store.clone(), mode, args.rate_limit())
        .await
        .context("loading the token key")?;
    let first_admin_token = if mode == AuthMode::Tokens
        && store.count_tokens().await.context("counting tokens")? == 0
    {
        let t = auth::create_token(
            &store,
            auth::DEFAULT_TENANT,
            Role::Admin,
            Some("created on first start"),
        )
        .await
        .context("creating the first admin token")?;
        println!(
            "First start: created admin token {} for tenant {:?} (shown only now; `motor-phm token create` makes more):\n{}",
            t.row.token_id,
            auth::DEFAULT_TENANT,
            t.token
        );
        Some(t.token)
    } else {
        None
    };

    let http_listener = TcpListener::bind(args.http_addr)
        .await
        .with_context(|| format!("binding REST {}", args.http_addr))?;
    let grpc_listener = TcpListener::bind(args.grpc_addr)
        .await
        .with_context(|| format!("binding gRPC {}", args.grpc_addr))?;
    let http_addr = http_listener.local_addr()?;
    let grpc_addr = grpc_listener.local_addr()?;

    let limits = HttpLimits {
        body_limit: args.body_limit,
        request_timeout: Duration::from_secs(args.request_timeout_secs),
        body_read_timeout: Duration::from_secs(args.body_read_timeout_secs.max(1)),
    };
    let conn_limits = ConnLimits {
        header_read_timeout: Duration::from_secs(args.header_read_timeout_secs.max(1)),
        max_connections: args.max_connections.max(1),
    };
    let rest = router(
        app.clone(),
        &limits,
        RestSecurity {
            auth: authenticator.clone(),
            browser: args.browser_policy(),
        },
    );

    let (health_reporter, health_service) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<MotorPhmServer<MotorPhmService>>()
        .await;
    // Reflection v1 and v1alpha: Python's grpcio reflection client speaks only v1alpha.
    let reflection_builder = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(pb::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let reflection = reflection_builder()
        .build_v1()
        .context("building the reflection service")?;
    let reflection_v1alpha = reflection_builder()
        .build_v1alpha()
        .context("building the v1alpha reflection service")?;
    let service = crate::grpc::auth::Authenticated::new(
        MotorPhmServer::new(MotorPhmService::new(app.clone()))
            .max_decoding_message_size(args.grpc_max_message)
            .max_encoding_message_size(args.grpc_max_message),
        authenticator.clone(),
    );
    let systems_service = crate::grpc::systems::SystemsAuth::new(
        crate::grpc::systems::SystemsServiceServer::new(crate::grpc::systems::SystemsGrpc::new(
            app.clone(),
        ))
        .max_decoding_message_size(args.grpc_max_message)
        .max_encoding_message_size(args.grpc_max_message),
        authenticator.clone(),
    );

    let token = CancellationToken::new();
    let grace = Duration::from_secs(args.shutdown_grace_secs);
    let t = token.clone();
    let task = tokio::spawn(async move {
        // Fits stop as soon as shutdown starts (they are re-queued); requests drain meanwhile.
        let jobs = {
            let app = app.clone();
            let t = t.clone();
            tokio::spawn(async move {
                t.cancelled().await;
                app.shutdown(grace).await;
            })
        };
        // Rate-limit state of idle tokens is dropped once a minute.
        let pruner = {
            let t = t.clone();
            let a = authenticator.clone();
            tokio::spawn(async move {
                let mut tick = tokio::time::interval(Duration::from_secs(60));
                loop {
                    tokio::select! {
                        () = t.cancelled() => break,
                        _ = tick.tick() => a.prune_rate_limits(),
                    }
                }
            })
        };
        let reporter = health_reporter.clone();
        let t_grpc = t.clone();
        let grpc = tonic::transport::Server::builder()
            .layer(tower::util::MapResponseLayer::new(
                crate::grpc::error::oversize_is_resource_exhausted,
            ))
            .add_service(health_service)
            .add_service(reflection)
            .add_service(reflection_v1alpha)
            .add_service(service)
            .add_service(systems_service)
            // tonic sets TCP_NODELAY only on listeners it binds itself; without it, Nagle's
            // algorithm holds a response's small frames back behind unacknowledged data.
            .serve_with_incoming_shutdown(
                tonic::transport::server::TcpIncoming::from(grpc_listener).with_nodelay(Some(true)),
                async move {
                    t_grpc.cancelled().await;
                    reporter
                        .set_not_serving::<MotorPhmServer<MotorPhmService>>()
                        .await;
                },
            );
        let http = serve_rest(http_listener, rest, conn_limits, t.clone());
        let result = tokio::try_join!(async { http.await.context("REST listener") }, async {
            grpc.await.context("gRPC listener")
        });
        t.cancel();
        let _ = jobs.await;
        let _ = pruner.await;
        store.close().await;
        tracing::info!("server stopped");
        result.map(|_| ())
    });
    tracing::info!(%http_addr, %grpc_addr, "motor-phm serving");
    Ok(RunningServer {
        http_addr,
        grpc_addr,
        first_admin_token,
        token,
        task,
    })
}

/// Connection limits of the REST listener.
#[derive(Clone, Copy, Debug)]
struct ConnLimits {
    header_read_timeout: Duration,
    max_connections: usize,
}

/// The REST accept loop: hyper's auto (HTTP/1.1 + h2c) connection builder with a timer, so
/// the header-read timeout works (axum::serve sets none: idle and slowloris connections
/// stayed open forever), a semaphore capping open connections, and graceful shutdown that
/// stops accepting and lets in-flight requests finish.
async fn serve_rest(
    listener: TcpListener,
    router: axum::Router,
    limits: ConnLimits,
    shutdown: CancellationToken,
) -> std::io::Result<()> {
    use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
    use hyper_util::server::conn::auto::Builder;
    use hyper_util::service::TowerToHyperService;
    let mut builder = Builder::new(TokioExecutor::new());
    builder
        .http1()
        .timer(TokioTimer::new())
        .header_read_timeout(limits.header_read_timeout)
        .keep_alive(true);
    builder
        .http2()
        .timer(TokioTimer::new())
        .keep_alive_interval(limits.header_read_timeout)
        .keep_alive_timeout(limits.header_read_timeout);
    let graceful = hyper_util::server::graceful::GracefulShutdown::new();
    let permits = std::sync::Arc::new(tokio::sync::Semaphore::new(limits.max_connections));
    loop {
        let permit = tokio::select! {
            () = shutdown.cancelled() => break,
            p = permits.clone().acquire_owned() => p.expect("the semaphore is never closed"),
        };
        let (stream, peer) = tokio::select! {
            () = shutdown.cancelled() => break,
            r = listener.accept() => match r {
                Ok(x) => x,
                Err(e) => {
                    // Out of file descriptors and the like: back off instead of spinning.
                    tracing::warn!(error = %e, "accepting a REST connection failed");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
        };
        let _ = stream.set_nodelay(true);
        let service = TowerToHyperService::new(router.clone());
        let conn = builder
            .serve_connection_with_upgrades(TokioIo::new(stream), service)
            .into_owned();
        let conn = graceful.watch(conn);
        tokio::spawn(async move {
            if let Err(e) = conn.await {
                tracing::debug!(%peer, error = %e, "REST connection ended with an error");
            }
            drop(permit);
        });
    }
    drop(listener);
    graceful.shutdown().await;
    Ok(())
}

/// Runs the server until SIGINT or SIGTERM, then shuts down gracefully.
///
/// # Errors
/// Startup failed or a listener failed.
pub async fn serve(args: ServeArgs) -> anyhow::Result<()> {
    let server = spawn(args).await?;
    let token = server.shutdown_token();
    tokio::spawn(async move {
        shutdown_signal().await;
        tracing::info!("shutdown signal received; draining");
        token.cancel();
    });
    server.wait().await
}

async fn shutdown_signal() {
    let ctrl_c = async {
        if let Err(e) = tokio::signal::ctrl_c().await {
            tracing::error!(error = %e, "cannot listen for ctrl-c");
            std::future::pending::<()>().await;
        }
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(e) => {
                tracing::error!(error = %e, "cannot listen for SIGTERM");
                std::future::pending::<()>().await;
            }
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {}
        () = terminate => {}
    }
}
