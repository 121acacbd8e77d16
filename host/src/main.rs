fn main() {
    #[cfg(feature = "failpoints")]
    let _failpoints = agentic_robotics::crash::setup();
    std::process::exit(agentic_robotics::cli::main());
}
