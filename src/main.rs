//! The `convoy` binary: everything lives in the library; `main` only hands over to the CLI.
fn main() -> std::process::ExitCode {
    convoy::cli::main()
}
