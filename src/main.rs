fn main() -> std::process::ExitCode {
    metagrain::cli::main()
}
