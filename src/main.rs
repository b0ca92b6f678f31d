fn main() {
    std::process::exit(sinfonia::cli::main());
}
