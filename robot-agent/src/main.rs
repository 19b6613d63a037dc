//! `robot-agent`: one robot process with a Rust controller. Started by the supervisor,
//! not by hand. It links no Python: a Python controller runs in `robot-agent-python`.

fn main() -> std::process::ExitCode {
    robot_agent::cli::main(
        "robot-agent",
        robot_agent::build_rust,
        robot_agent::reads_nothing,
    )
}
