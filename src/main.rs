//! The `motor-phm` binary; see [`motor_phm::cli`].

fn main() -> std::process::ExitCode {
    motor_phm::cli::main()
}
