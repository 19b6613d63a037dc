//! The CI smoke run of the benchmark suite: `benches/performance/` as a test target, so
//! that `cargo test --workspace` runs every part once (see that folder's `main.rs`).

#[path = "../benches/performance/main.rs"]
mod performance;

fn main() {
    performance::main()
}
