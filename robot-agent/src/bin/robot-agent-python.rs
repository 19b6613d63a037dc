//! `robot-agent-python`: one robot process that can also run a Python controller (it
//! embeds CPython). The supervisor starts it only for robots whose controller is Python.

fn main() -> std::process::ExitCode {
    robot_agent::cli::main(
        robot_agent::PYTHON_BINARY,
        robot_agent::build,
        robot_agent::python::readable,
    )
}
