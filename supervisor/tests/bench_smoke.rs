//! The CI smoke run of the benchmark suite: `benches/performance.rs` as a test target, so
//! that `cargo test --workspace` runs every part once (see that file's header).

#[path = "../benches/performance.rs"]
mod performance;

fn main() {
    performance::main()
}
