//! Lossless ingest under `kill -9`: with every role a real `corral` process, the archiver is
//! killed with SIGKILL several times at random moments while scripted operators collect
//! (restarted each time on the same dataset directory), and one worker is killed with SIGKILL
//! after it finished an episode the archiver had not committed yet (the archiver was down),
//! then restarted on the same spool.
//!
//! It proves the durability promise end to end: every episode a worker announced as finished
//! (`EpisodeEnded`, not aborted — taken from a subscription to every session's events) ends up
//! in the dataset exactly once, with all its steps and a content hash that verifies, and the
//! workers' spools are empty afterwards. It exists because the pieces (fsync before `Committed`,
//! the worker's spool, idempotent commits, torn-tail recovery) only add up to "nothing lost,
//! nothing doubled" if they work together across real process deaths.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use corral_wire::Message;
use corral_wire::record::EpisodeOutcome;
use corral_wire::worker_to_teleop::SessionEventKind;

use crate::multiprocess::{Proc, log_of};

const WORKERS: [&str; 2] = ["w1", "w2"];
const BOTS: [&str; 4] = ["op1", "op2", "op3", "op4"];
/// Log names of the successive archiver processes (a restarted process gets a fresh log).
const ARCHIVERS: [&str; 6] = [
    "archiver-1",
    "archiver-2",
    "archiver-3",
    "archiver-4",
    "archiver-5",
    "archiver-6",
];
/// Archiver kills while collecting, before the worker round (which kills it once more).
const ARCHIVER_ROUNDS: usize = 3;

/// A small xorshift generator: the kill moments are random, and the seed is printed so that a
/// failing run can be replayed by setting `CORRAL_KILL9_SEED`.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }

    fn millis(&mut self, lo: u64, hi: u64) -> Duration {
        Duration::from_millis(lo + self.next() % (hi - lo))
    }
}

/// Every finished (not aborted) episode any worker announced: id → steps.
struct Announced {
    episodes: Arc<Mutex<BTreeMap<String, u32>>>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Announced {
    /// Subscribes to every session's events; returns once the subscription is declared.
    fn start(endpoint: &str) -> Announced {
        let episodes = Arc::new(Mutex::new(BTreeMap::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let bus_config = corral_bus::BusConfig::client(vec![endpoint.to_string()]);
        let (eps, stop2) = (episodes.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(1)
                .enable_all()
                .build()
                .unwrap();
            rt.block_on(async move {
                let deadline = Instant::now() + Duration::from_secs(20);
                let bus = loop {
                    match corral_bus::Bus::open(&bus_config).await {
                        Ok(bus) => break bus,
                        Err(e) if Instant::now() < deadline => {
                            eprintln!("event subscriber: router not up yet ({e})");
                            tokio::time::sleep(Duration::from_millis(200)).await;
                        }
                        Err(e) => panic!("event subscriber cannot connect: {e}"),
                    }
                };
                let mut queue = bus
                    .subscribe_queue(corral_bus::keys::ALL_SESSION_EVENTS, 4096)
                    .await
                    .unwrap();
                ready_tx.send(()).unwrap();
                while !stop2.load(Ordering::Relaxed) {
                    let Ok(Some(r)) =
                        tokio::time::timeout(Duration::from_millis(200), queue.recv()).await
                    else {
                        continue;
                    };
                    if let Message::SessionEvent(e) = r.message
                        && let SessionEventKind::EpisodeEnded {
                            episode_id,
                            outcome,
                            steps,
                        } = e.kind
                        && outcome != EpisodeOutcome::Aborted
                    {
                        let previous = eps.lock().unwrap().insert(episode_id.clone(), steps);
                        assert!(previous.is_none(), "{episode_id} announced twice");
                    }
                }
                bus.close().await;
            });
        });
        ready_rx
            .recv_timeout(Duration::from_secs(30))
            .expect("event subscription declared");
        Announced {
            episodes,
            stop,
            thread: Some(thread),
        }
    }

    fn snapshot(&self) -> BTreeMap<String, u32> {
        self.episodes.lock().unwrap().clone()
    }

    fn stop(mut self) -> BTreeMap<String, u32> {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.join().unwrap();
        }
        self.snapshot()
    }
}

fn signal(p: &Proc, sig: &str) {
    let pid = p.pid().to_string();
    assert!(
        Command::new("kill")
            .args([sig, &pid])
            .status()
            .unwrap()
            .success(),
        "kill {sig} {}",
        p.name
    );
}

/// SIGKILL, then reap.
fn kill9(mut p: Proc) {
    signal(&p, "-KILL");
    let status = p.wait(Duration::from_secs(10));
    assert!(!status.success(), "{} survived SIGKILL", p.name);
}

/// Spooled episode files (finished and temporary) in a worker's spool directory.
fn spooled(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut files: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.ends_with(".episode") || n.ends_with(".episode.tmp"))
        })
        .collect();
    files.sort();
    files
}

fn wait_for(what: &str, secs: u64, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(secs);
    while !done() {
        assert!(
            Instant::now() < deadline,
            "timed out after {secs} s: {what}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn commits(dir: &Path, archiver: &str) -> usize {
    log_of(dir, archiver).matches(" committed").count()
}

#[test]
fn archiver_and_worker_killed_with_sigkill_lose_and_duplicate_nothing() {
    let started = Instant::now();
    let seed = std::env::var("CORRAL_KILL9_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| corral_wire::unix_now_ns() | 1);
    let mut rng = Rng(seed);
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().to_path_buf();
    let endpoint = corral_bus::free_tcp_endpoint().unwrap();
    let mut ops = String::new();
    for (i, op) in BOTS.iter().enumerate() {
        ops.push_str(&format!(
            "[[coordinator.operators]]\nid = \"{op}\"\ntoken = \"secret-{i}\"\nproficiency = \"better\"\n\n"
        ));
    }
    // Lockstep: scripted operators step as fast as the round trip allows, so the plan takes
    // seconds, not minutes, and still leaves room for several archiver deaths.
    std::fs::write(
        dir.join("corral.toml"),
        format!(
            r#"[bus]
mode = "client"
connect = ["{endpoint}"]

[coordinator]
episodes_per_session = 3
lockstep = true
state_path = "coordinator.sqlite"

[[coordinator.plan.tasks]]
task_id = "pendulum-swingup"
embodiment = "pendulum"
target_episodes = 40
control_rate_hz = 20.0

[[coordinator.plan.tasks]]
task_id = "cartpole-balance"
embodiment = "cartpole"
target_episodes = 40
control_rate_hz = 50.0

[worker]
spool_dir = "spools"
commit_timeout_s = 3.0

{ops}"#
        ),
    )
    .unwrap();
    let config = dir.join("corral.toml").to_str().unwrap().to_string();
    let data = dir.join("dataset").to_str().unwrap().to_string();
    let spool_of = |w: &str| dir.join("spools").join(w);

    let router = Proc::start("router", &["router", "--listen", &endpoint], &dir);
    let announced = Announced::start(&endpoint);
    let start_archiver = |n: usize| {
        Proc::start(
            ARCHIVERS[n],
            &["--config", &config, "archiver", "--out", &data],
            &dir,
        )
    };
    let start_worker = |name: &'static str, id: &str| {
        Proc::start(
            name,
            &["--config", &config, "worker", "--id", id, "--capacity", "2"],
            &dir,
        )
    };
    let mut archiver = start_archiver(0);
    let mut archivers_started = 1;
    let coordinator = Proc::start("coordinator", &["--config", &config, "coordinator"], &dir);
    let mut workers: BTreeMap<&str, Proc> = WORKERS
        .iter()
        .map(|id| (*id, start_worker(id, id)))
        .collect();
    let mut bots: Vec<Proc> = BOTS
        .iter()
        .enumerate()
        .map(|(i, op)| {
            let token = format!("secret-{i}");
            Proc::start(
                op,
                &[
                    "--config",
                    &config,
                    "teleop",
                    "--bot",
                    "--operator",
                    op,
                    "--token",
                    &token,
                ],
                &dir,
            )
        })
        .collect();
    let bots_running = |bots: &Vec<Proc>| bots.iter().any(alive);

    // Rounds 1..=3: the archiver dies at a random moment after it has committed something, and
    // comes back on the same dataset after a random outage.
    let mut rounds: Vec<String> = Vec::new();
    for round in 1..=ARCHIVER_ROUNDS {
        let name = ARCHIVERS[archivers_started - 1];
        wait_for("the archiver committing", 60, || commits(&dir, name) >= 1);
        std::thread::sleep(rng.millis(100, 1500));
        let committed = commits(&dir, name);
        kill9(archiver);
        let outage = rng.millis(200, 1500);
        std::thread::sleep(outage);
        rounds.push(format!(
            "  round {round}: kill -9 archiver after {committed} commits in its run, down {} ms",
            outage.as_millis()
        ));
        archiver = start_archiver(archivers_started);
        archivers_started += 1;
        assert!(
            bots_running(&bots),
            "the plan completed before round {round}: make it larger"
        );
    }

    // Round 4: the archiver dies again; while it is down a worker finishes episodes into its
    // spool; that worker is killed with SIGKILL and restarted on the same spool.
    let name = ARCHIVERS[archivers_started - 1];
    wait_for("the archiver committing", 60, || commits(&dir, name) >= 1);
    kill9(archiver);
    wait_for("a worker spooling while the archiver is down", 60, || {
        WORKERS.iter().any(|w| !spooled(&spool_of(w)).is_empty())
    });
    // Freeze the operators (lockstep sessions step only on actions), so that no episode is
    // between its announcement and its spool file when the worker dies.
    for b in &bots {
        signal(b, "-STOP");
    }
    let mut last = (Vec::new(), Vec::new());
    wait_for("the spools settling", 20, || {
        std::thread::sleep(Duration::from_millis(300));
        let now = (
            spooled(&spool_of(WORKERS[0])),
            spooled(&spool_of(WORKERS[1])),
        );
        let settled = now == last;
        last = now;
        settled
    });
    let victim = *WORKERS
        .iter()
        .max_by_key(|w| spooled(&spool_of(w)).len())
        .unwrap();
    let victim_files = spooled(&spool_of(victim));
    assert!(!victim_files.is_empty());
    let victim_episodes: BTreeSet<String> = victim_files
        .iter()
        .map(|f| {
            assert!(
                f.extension().is_some_and(|e| e == "episode"),
                "a spool write was cut: {}",
                f.display()
            );
            match corral_wire::decode(&std::fs::read(f).unwrap()).unwrap() {
                // The worker spools what it sends: the record with its signed statement.
                Message::SignedEpisode(e) => e.record.meta.episode_id,
                other => panic!("{} holds a {}", f.display(), other.kind()),
            }
        })
        .collect();
    kill9(workers.remove(victim).unwrap());
    for b in &bots {
        signal(b, "-CONT");
    }
    // The spool survives the process: the same files are still there.
    assert_eq!(spooled(&spool_of(victim)), victim_files);
    rounds.push(format!(
        "  round 4: kill -9 archiver; kill -9 worker {victim} holding {} uncommitted episodes \
         in its spool; both restarted",
        victim_episodes.len()
    ));
    std::thread::sleep(rng.millis(200, 1000));
    let restarted_name = if victim == "w1" {
        "w1-restarted"
    } else {
        "w2-restarted"
    };
    workers.insert(victim, start_worker(restarted_name, victim));
    archiver = start_archiver(archivers_started);
    archivers_started += 1;

    // The plan completes; then every spool drains.
    for b in bots.iter_mut() {
        let name = b.name;
        let status = b.wait(Duration::from_secs(120));
        assert!(status.success(), "{name} failed:\n{}", log_of(&dir, name));
    }
    wait_for("every worker spool draining", 60, || {
        WORKERS.iter().all(|w| spooled(&spool_of(w)).is_empty())
    });
    let restarted_log = log_of(&dir, restarted_name);
    assert!(
        restarted_log.contains("re-queueing episodes found in the spool"),
        "{restarted_log}"
    );
    for (_, w) in std::mem::take(&mut workers) {
        let name = w.name;
        assert!(
            w.stop(Duration::from_secs(30)).success(),
            "{name}:\n{}",
            log_of(&dir, name)
        );
    }
    let announced = announced.stop();
    let _ = coordinator.stop(Duration::from_secs(20));
    assert!(archiver.stop(Duration::from_secs(20)).success());
    router.stop(Duration::from_secs(10));

    // Every announced episode is in the dataset exactly once, whole.
    let reader = corral_dataset::DatasetReader::open(Path::new(&data)).unwrap();
    let stored: usize = reader
        .info()
        .unwrap()
        .shards
        .iter()
        .map(|s| s.episodes as usize)
        .sum();
    let unique: BTreeSet<&str> = reader
        .episodes()
        .iter()
        .map(|m| m.episode_id.as_str())
        .collect();
    let duplicated = stored - unique.len();
    let mut lost = Vec::new();
    for (id, steps) in &announced {
        if !unique.contains(id.as_str()) {
            lost.push(id.clone());
            continue;
        }
        // Checks the content hash too.
        let record = reader.read_episode(id).unwrap();
        assert_eq!(record.steps.len(), *steps as usize, "steps of {id}");
        assert_eq!(record.meta.length, *steps, "length tag of {id}");
    }
    let unannounced: Vec<&str> = unique
        .iter()
        .filter(|id| !announced.contains_key(**id))
        .copied()
        .collect();
    let shards = reader.info().unwrap().shards.len();
    println!(
        "kill -9 rounds (seed {seed}; replay with CORRAL_KILL9_SEED={seed}), {:.1} s:",
        started.elapsed().as_secs_f64()
    );
    for r in &rounds {
        println!("{r}");
    }
    println!(
        "  {:>6}  {:>17}  {:>9}  {:>4}  {:>10}  {:>6}",
        "rounds", "episodes finished", "committed", "lost", "duplicated", "shards"
    );
    println!(
        "  {:>6}  {:>17}  {:>9}  {:>4}  {:>10}  {:>6}",
        rounds.len(),
        announced.len(),
        unique.len(),
        lost.len(),
        duplicated,
        shards
    );
    assert!(
        announced.len() >= 80,
        "the plan needs 80 episodes: {announced:?}"
    );
    assert!(
        lost.is_empty(),
        "announced but not in the dataset: {lost:?}"
    );
    assert_eq!(duplicated, 0, "episodes stored more than once");
    assert!(
        unannounced.is_empty(),
        "in the dataset but never announced: {unannounced:?}"
    );
    for id in &victim_episodes {
        assert!(
            unique.contains(id.as_str()),
            "{id} was in the killed worker's spool"
        );
    }
    assert_eq!(archivers_started, ARCHIVER_ROUNDS + 2);
    // Nothing refused, nothing set aside, nothing left.
    for w in WORKERS {
        let spool = spool_of(w);
        assert!(spooled(&spool).is_empty(), "{w}'s spool is not empty");
        for sub in [corral_worker::REJECTED_DIR, corral_worker::CORRUPT_DIR] {
            let left = std::fs::read_dir(spool.join(sub)).map_or(0, |d| d.count());
            assert_eq!(left, 0, "{w}'s spool has files in {sub}/");
        }
    }
    python_reader(Path::new(&data), unique.len());
}

/// Whether a child process is still running (not exited, not a zombie waiting to be reaped).
fn alive(p: &Proc) -> bool {
    std::fs::read_to_string(format!("/proc/{}/stat", p.pid()))
        .ok()
        .and_then(|stat| {
            let state = stat.rsplit_once(')')?.1.trim_start().chars().next()?;
            Some(state != 'Z' && state != 'X')
        })
        .unwrap_or(false)
}

/// The independent Python reader agrees on the count (torn tails of the killed archivers
/// included). Skipped without python3 + `mcap`, unless CORRAL_REQUIRE_PYTHON is set.
fn python_reader(data: &Path, episodes: usize) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/read_dataset.py");
    let have = Command::new("python3")
        .args(["-c", "import mcap.reader"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !have {
        assert!(
            std::env::var_os("CORRAL_REQUIRE_PYTHON").is_none(),
            "CORRAL_REQUIRE_PYTHON is set but python3 with the `mcap` package is missing"
        );
        eprintln!("skipped the Python reader: python3 with `mcap` is not installed");
        return;
    }
    let out = Command::new("python3")
        .arg(script)
        .arg(data)
        .args(["--expect-episodes", &episodes.to_string()])
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{text}");
    println!("  {}", text.trim());
}
