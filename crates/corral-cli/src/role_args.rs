//! The arguments of the roles (`up`, router, coordinator, worker, archiver, teleop client,
//! status) and of how each joins the bus; a leaf module, shared by `config.rs` and the
//! commands.

use std::path::PathBuf;

use clap::Args;

/// How a role joins the bus; every flag overrides the config file's `[bus]`.
#[derive(Debug, Args, Clone, Default)]
pub struct BusArgs {
    /// Zenoh mode: peer, client or router.
    #[arg(long)]
    pub mode: Option<String>,
    /// Endpoint to connect to, e.g. tcp/10.0.0.5:7447 (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[arg(long)]
    pub listen: Vec<String>,
    /// Turn on multicast scouting (off by default: discovery stays explicit).
    #[arg(long)]
    pub multicast_scouting: bool,
    /// A full Zenoh JSON5 config file (TLS, access control); the flags above apply on top.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Mutual TLS: the directory of certificates (ca.pem, <identity>.pem, <identity>-key.pem,
    /// made by deploy/tls/gen-certs.sh). Use tls/… endpoints with it.
    #[arg(long)]
    pub tls_dir: Option<PathBuf>,
    /// This role's identity under --tls-dir: its certificate's common name. Default: the role
    /// (router, coordinator, archiver, gateway), `worker-<id>` for a worker, or the operator id.
    #[arg(long)]
    pub identity: Option<String>,
    /// Allow plain tcp/ (or udp/) endpoints beyond loopback (127.0.0.0/8, ::1, localhost).
    /// Such links are neither authenticated nor encrypted: anyone on the network can read and
    /// forge every message. Without this flag they are refused; use tls/ with --tls-dir.
    #[arg(long, env = "CORRAL_INSECURE", value_parser = clap::builder::BoolishValueParser::new())]
    pub insecure: bool,
}

#[derive(Debug, Args)]
pub struct UpArgs {
    /// Scripted operators collecting at once.
    #[arg(long, default_value_t = 3)]
    pub operators: u32,
    /// Episodes each operator collects.
    #[arg(long, default_value_t = 4)]
    pub episodes: u32,
    /// Simulator workers.
    #[arg(long, default_value_t = 2)]
    pub workers: u32,
    /// Sessions each worker hosts at once.
    #[arg(long, default_value_t = 4)]
    pub capacity: u32,
    /// Task to collect, `TASK` or `TASK:EMBODIMENT` (repeatable); episodes are spread evenly.
    /// Default: the pendulum swing-up and the cart-pole balance.
    #[arg(long = "task")]
    pub tasks: Vec<String>,
    /// Tasks to collect as one comma-separated list, e.g.
    /// `pendulum-swingup,lift:franka,reach:ur5`; `all` = every task on every embodiment the
    /// simulator lists. Adds to `--task`.
    #[arg(long = "tasks", value_delimiter = ',')]
    pub task_list: Vec<String>,
    /// Dataset directory.
    #[arg(long, default_value = "data")]
    pub out: PathBuf,
    /// Step once per action instead of in real time (fast, for scripted collection).
    #[arg(long)]
    pub lockstep: bool,
    /// Router endpoint to listen on. Default: a free port on 127.0.0.1.
    #[arg(long)]
    pub listen: Option<String>,
    /// Give up if collection takes longer than this many seconds.
    #[arg(long, default_value_t = 600)]
    pub timeout_s: u64,
    /// How the scripted operators drive, as a comma-separated list of `PROFICIENCY[:STYLE]`
    /// (proficiency worse|okay|better|expert, style gentle|nominal|aggressive, default nominal)
    /// given to the operators in turn, e.g. `better:gentle,better:aggressive` for operators of
    /// one skill and two styles. Default: better:gentle, okay:aggressive, worse:nominal.
    #[arg(long, value_delimiter = ',')]
    pub profiles: Vec<String>,
}

#[derive(Debug, Args)]
pub struct RouterArgs {
    #[command(flatten)]
    pub bus: BusArgs,
    /// Enforce corral's access control (needs --tls-dir and tls/ endpoints): an allow-list per
    /// identity; each operator of the config file's registry may use only its own sessions'
    /// keys, each worker of --acl-worker only its own control key, and only the coordinator
    /// and the archiver may hold their roles.
    #[arg(long)]
    pub access_control: bool,
    /// Another operator id to admit under --access-control (repeatable), besides the
    /// registry's.
    #[arg(long = "acl-operator")]
    pub acl_operators: Vec<String>,
    /// A worker id to admit under --access-control (repeatable, or comma-separated): worker ID
    /// presents the certificate `worker-ID`. At least one is needed.
    #[arg(long = "acl-worker", value_delimiter = ',')]
    pub acl_workers: Vec<String>,
}

#[derive(Debug, Args, Default)]
pub struct CoordinatorArgs {
    #[command(flatten)]
    pub bus: BusArgs,
    /// Sessions run in lockstep (scripted operators).
    #[arg(long)]
    pub lockstep: bool,
    /// The file of the key that signs session grants (0600; made on first start). Default:
    /// `coordinator.key` beside the state database.
    #[arg(long)]
    pub key: Option<PathBuf>,
    /// Count only commits whose receipts this archiver key signed (64 hex digits, or a file
    /// holding them; `corral archiver --print-key`). Default: the first key an archiver
    /// announces, pinned beside the signing key.
    #[arg(long)]
    pub archiver_key: Option<String>,
    /// Print the public key of the grant-signing key (for workers' --coordinator-key) and exit.
    #[arg(long)]
    pub print_key: bool,
}

#[derive(Debug, Args, Default)]
pub struct WorkerArgs {
    #[command(flatten)]
    pub bus: BusArgs,
    /// Worker id, unique in the fleet. Default: from the config file, else the host name.
    #[arg(long)]
    pub id: Option<String>,
    /// Sessions hosted at once.
    #[arg(long)]
    pub capacity: Option<u32>,
    /// Open sessions only for grants this coordinator key signed (64 hex digits, or a file
    /// holding them; `corral coordinator --print-key`). Default: the key of the first grant,
    /// pinned in the spool directory.
    #[arg(long)]
    pub coordinator_key: Option<String>,
    /// The file of the key that signs this worker's episode statements (0600; made on first
    /// start). Default: `worker.key` in the spool directory.
    #[arg(long)]
    pub key: Option<PathBuf>,
}

#[derive(Debug, Args, Default)]
pub struct ArchiverArgs {
    #[command(flatten)]
    pub bus: BusArgs,
    /// Dataset directory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The file of the key that signs commit receipts (0600; made on first start). Default:
    /// `<out>.archiver.key`, beside the dataset directory.
    #[arg(long)]
    pub key: Option<PathBuf>,
    /// Print the public key of the receipt-signing key (for the coordinator's --archiver-key)
    /// and exit.
    #[arg(long)]
    pub print_key: bool,
    /// Commit only episodes granted by this coordinator key (64 hex digits, or a file holding
    /// them), or by a key it rotated to. Default: the first grant's key, pinned beside the
    /// archiver's key file (`data.archiver.key` → `data.archiver.coordinator.pub`).
    #[arg(long)]
    pub coordinator_key: Option<String>,
}

#[derive(Debug, Args)]
pub struct TeleopArgs {
    #[command(flatten)]
    pub bus: BusArgs,
    /// Drive with the scripted operator instead of the terminal client.
    #[arg(long, conflicts_with = "replay")]
    pub bot: bool,
    /// Operator id.
    #[arg(long)]
    pub operator: Option<String>,
    /// Operator token (or CORRAL_TOKEN).
    #[arg(long, env = "CORRAL_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Scripted skill in [0, 1] (the older scale; sets the proficiency: 1 expert, from 0.75
    /// better, from 0.5 okay, below worse). `--proficiency` wins.
    #[arg(long)]
    pub skill: Option<f64>,
    /// How hard the scripted operator drives: gentle, nominal or aggressive.
    #[arg(long)]
    pub style: Option<String>,
    /// How well the scripted operator drives: worse, okay, better or expert.
    #[arg(long)]
    pub proficiency: Option<String>,
    /// Steps between an observation and the command answering it.
    #[arg(long)]
    pub reaction_delay: Option<u32>,
    /// Perturb once per episode and let the expert recover (recovery demonstrations).
    #[arg(long)]
    pub recovery: bool,
    /// Stop after this many episodes.
    #[arg(long)]
    pub episodes: Option<u32>,
    /// Read a gamepad too (terminal client).
    #[arg(long)]
    pub gamepad: bool,
    /// Key and gamepad bindings layered over the built-in ones (TOML shaped like
    /// config/teleop.toml; every entry optional).
    #[arg(long)]
    pub mapping: Option<PathBuf>,
    /// Show a latency warning when the median round trip exceeds this, milliseconds.
    #[arg(long, default_value_t = 100)]
    pub latency_warning_ms: u64,
    /// Start each next episode without waiting for the start key.
    #[arg(long)]
    pub auto_start: bool,
    /// Redraws per second at most (terminal client).
    #[arg(long, default_value_t = 60, value_parser = clap::value_parser!(u32).range(1..))]
    pub max_fps: u32,
    /// The terminal client's log file (the screen is the HUD's); default corral-teleop.log in
    /// the temporary directory.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Replay this recorded episode: its commanded actions are streamed as an operator would
    /// (demos, load tests).
    #[arg(long, requires = "dataset")]
    pub replay: Option<String>,
    /// Dataset holding the episode to replay.
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// How many times to replay the episode.
    #[arg(long = "loop", value_name = "N", default_value_t = 1,
          value_parser = clap::value_parser!(u32).range(1..))]
    pub loops: u32,
}

#[derive(Debug, Args)]
pub struct StatusArgs {
    #[command(flatten)]
    pub bus: BusArgs,
    /// Print the status as JSON (for scripts) instead of tables.
    #[arg(long)]
    pub json: bool,
    /// How long to wait for the coordinator's answer, seconds.
    #[arg(long, default_value_t = 5)]
    pub timeout_s: u64,
    /// Also judge each operator's data in this dataset directory (the archiver's, e.g.
    /// `data`): the audit's quality score (0–100, 50 = on par with the other operators of the
    /// same tasks) and its flags, beside the coordinator's view.
    #[arg(long)]
    pub dataset: Option<PathBuf>,
}
