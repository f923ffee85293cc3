//! The `relpose` binary: the command line of [`relpose_cli`].

fn main() -> std::process::ExitCode {
    std::process::ExitCode::from(relpose_cli::run(std::env::args_os()))
}
