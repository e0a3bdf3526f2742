//! The main job: the whole FlowCorrect stack on the built-in simulator (see `demo`).

fn main() -> std::process::ExitCode {
    demo::main()
}
