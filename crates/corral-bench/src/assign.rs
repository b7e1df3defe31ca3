//! `corral bench assign`: coordinator assignment decisions for simulated operators and
//! workers, no bus, in memory and on a SQLite file.

/// Times `decisions` join decisions in memory (a tenth of them on a SQLite file) for
/// `operators` operators and `workers` workers, and prints both.
pub fn run(operators: usize, workers: usize, decisions: usize) -> crate::Result<()> {
    let memory = corral_coordinator::bench::assign(operators, workers, decisions, None)?;
    println!("in-memory store: {memory}");
    let dir = crate::tempdir()?;
    let file = corral_coordinator::bench::assign(
        operators,
        workers,
        (decisions / 10).max(1),
        Some(&dir.join("state.db")),
    );
    let _ = std::fs::remove_dir_all(&dir);
    println!("SQLite file (WAL, synchronous=FULL): {}", file?);
    println!("target: p99 < 1 ms per decision");
    Ok(())
}
