use std::process::ExitCode;

fn main() -> ExitCode {
    heatflex::cli::main()
}
