//! The `motor-phm` binary; see [`motor_phm::cli`] and, for `serve`, [`motor_phm::server`].

use clap::Parser;

/// `motor-phm serve`: the REST and gRPC server.
#[derive(Debug, Parser)]
#[command(
    name = "motor-phm serve",
    bin_name = "motor-phm serve",
    about = "Serve the REST (axum) and gRPC (tonic) APIs over a SQLite database"
)]
struct ServeCli {
    #[command(flatten)]
    args: motor_phm::server::ServeArgs,
}

fn main() -> std::process::ExitCode {
    let mut argv = std::env::args_os();
    let program = argv.next();
    let rest: Vec<_> = argv.collect();
    if rest.first().is_some_and(|a| a == "serve") {
        let cli = ServeCli::parse_from(program.into_iter().chain(rest.into_iter().skip(1)));
        return serve(cli.args);
    }
    motor_phm::cli::main()
}

fn serve(args: motor_phm::server::ServeArgs) -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "motor_phm=info,tower_http=info".into()),
        )
        .init();
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    match runtime.block_on(motor_phm::server::serve(args)) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
