//! `cargo bench -p corral-coordinator`: assignment decisions with 1000 simulated operators and
//! 200 workers (pure state machine, no bus). Target: p99 decision time under 1 ms.

fn main() -> Result<(), corral_coordinator::CoordinatorError> {
    let memory = corral_coordinator::bench::assign(1000, 200, 50_000, None)?;
    println!("in-memory store: {memory}");
    let dir = std::env::temp_dir().join(format!("corral-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)
        .map_err(|e| corral_coordinator::CoordinatorError::Config(e.to_string()))?;
    let file = corral_coordinator::bench::assign(1000, 200, 5_000, Some(&dir.join("state.db")))?;
    println!("SQLite file (WAL, synchronous=FULL): {file}");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
