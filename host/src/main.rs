fn main() {
    #[cfg(feature = "failpoints")]
    let _failpoints = agentic_core::crash::setup();
    std::process::exit(agentic_robotics::cli::main());
}
