//! The command line: `heatflex simulate …`.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use chrono::NaiveDate;
use clap::{Parser, Subcommand};
use heatflex_env::write_trace_csv;
use heatflex_house::{Dataset, HouseParams};

use crate::controllers::Controllers;
use crate::evaluation;
use crate::plots;
use crate::report;
use crate::simulate::{FlexSchedule, PlantSpec, SimulationReport, SimulationRequest, simulate};

#[derive(Debug, Parser)]
#[command(
    name = "heatflex",
    version,
    about = "Heat-pump flexibility for aggregators, computed by simulation"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Simulate one controller over a period and print its KPIs.
    Simulate(SimulateArgs),
    /// Serve the HTTP API (embedded SQLite file, shipped policies and data).
    Serve(Box<ServeArgs>),
    /// Print the OpenAPI document the service serves (openapi/openapi.json).
    Openapi,
    /// Run a season evaluation locally and write its report, tables and results to a folder.
    Evaluate(EvaluateArgs),
    /// Calibrate a house's twin to its meter history and write the report and parameters.
    Calibrate(crate::calibration_cli::CalibrateArgs),
    /// Write a synthetic house's meter history with its true and known parameters (the houses
    /// the calibration is tested on).
    SyntheticHouse(crate::calibration_cli::SyntheticArgs),
    /// Play a real house against a server: its own plant and noisy sensors, telemetry every
    /// control step through the gateway API, the plan's instructions when it has them and its
    /// own heating curve when not (or when asked to refuse them).
    EmulateHouse(crate::emulate_cli::EmulateArgs),
    /// Generated reports.
    #[command(subcommand)]
    Report(ReportCommand),
    /// UFTP signing keys.
    #[command(subcommand)]
    Keys(KeysCommand),
    /// Aggregator accounts (against the database).
    #[command(subcommand)]
    Accounts(crate::access_cli::AccountsCommand),
    /// API tokens (against the database).
    #[command(subcommand)]
    Tokens(crate::access_cli::TokensCommand),
    /// Bring the database's schema up to date and exit (a server does it on start too): the
    /// separate step of a deployment that migrates before it rolls out new replicas.
    Migrate(crate::access_cli::DbArg),
}

#[derive(Debug, Subcommand)]
enum KeysCommand {
    /// Print a new Ed25519 key pair in libsodium format (base64): the public key for the
    /// peers' registries, the private key for HEATFLEX_UFTP_SIGNING_KEY.
    Generate,
}

#[derive(Debug, clap::Args)]
struct ServeArgs {
    /// Address to listen on (loopback by default).
    #[arg(long, env = "HEATFLEX_BIND", default_value = "127.0.0.1:8080")]
    bind: std::net::SocketAddr,
    /// The database: a SQLite file (created and migrated on start) or a postgres:// URL (the
    /// database must exist; its tables are made on start), shared by several replicas.
    #[arg(long, env = "HEATFLEX_DB", default_value = "heatflex.db")]
    db: crate::store::DatabaseUrl,
    /// Where the first start writes the admin token it makes (owner-only). Default: next to a
    /// SQLite file; with PostgreSQL no token is made unless this is given (make one with
    /// `heatflex tokens create`).
    #[arg(long, env = "HEATFLEX_ADMIN_TOKEN_FILE")]
    admin_token_file: Option<PathBuf>,
    #[arg(long, env = "HEATFLEX_POLICIES")]
    policies: Option<PathBuf>,
    /// Largest accepted request body (bytes).
    #[arg(long, env = "HEATFLEX_BODY_LIMIT", default_value_t = crate::http::DEFAULT_BODY_LIMIT_BYTES)]
    body_limit: usize,
    /// heatflex's Internet domain as a UFTP aggregator (enables the UFTP endpoint).
    #[arg(long, env = "HEATFLEX_UFTP_DOMAIN", requires = "uftp_key")]
    uftp_domain: Option<String>,
    /// Its signing key: base64 libsodium private key (see `heatflex keys generate`).
    #[arg(
        long,
        env = "HEATFLEX_UFTP_SIGNING_KEY",
        hide_env_values = true,
        group = "uftp_key"
    )]
    uftp_signing_key: Option<String>,
    /// ... or a file holding it.
    #[arg(long, env = "HEATFLEX_UFTP_SIGNING_KEY_FILE", group = "uftp_key")]
    uftp_signing_key_file: Option<PathBuf>,
    /// Minutes a received UFTP message's TimeStamp may lie from this server's clock, either way.
    #[arg(long, env = "HEATFLEX_UFTP_TIMESTAMP_WINDOW_MINUTES", default_value_t = 180, value_parser = clap::value_parser!(u64).range(1..=10_080))]
    uftp_timestamp_window_minutes: u64,
    /// TOML file of `[[participant]]` tables (domain, role, public_key, endpoint) registered at start.
    #[arg(long, env = "HEATFLEX_PARTICIPANTS")]
    participants: Option<PathBuf>,
    /// Seconds a received UFTP message, and a peer's outbox, are held by the process working on
    /// them without renewing: how long a stopped server's UFTP work waits before another takes it.
    #[arg(long, env = "HEATFLEX_UFTP_LEASE_SECONDS", default_value_t = 30, value_parser = clap::value_parser!(u64).range(3..=3600))]
    uftp_lease_seconds: u64,
    /// Seconds an evaluation worker holds its job without renewing: how long a job of a stopped
    /// server waits before another takes it over.
    #[arg(long, env = "HEATFLEX_JOB_LEASE_SECONDS", default_value_t = 30, value_parser = clap::value_parser!(u64).range(3..=3600))]
    job_lease_seconds: u64,
    /// Seconds between an idle evaluation worker's looks for work it was not told of: a job
    /// whose lease ran out, or (on SQLite never, on PostgreSQL rarely) a notice lost with the
    /// database connection. Queued jobs and portfolio shards wake the workers of every replica at
    /// once.
    #[arg(long, env = "HEATFLEX_JOB_POLL_SECONDS", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=3600))]
    job_poll_seconds: u64,
    /// Evaluation jobs this server runs at once (each on one core).
    #[arg(long, env = "HEATFLEX_EVALUATION_WORKERS", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=64))]
    evaluation_workers: u64,
    /// Threads one evaluation's buildings are split over (default: the machine's cores).
    #[arg(long, env = "HEATFLEX_EVALUATION_THREADS", value_parser = clap::value_parser!(u64).range(1..=1024))]
    evaluation_threads: Option<u64>,
    /// Buildings per shard of a portfolio evaluation, the unit the workers of every replica on
    /// the database take.
    #[arg(long, env = "HEATFLEX_PORTFOLIO_SHARD_BUILDINGS", default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    portfolio_shard_buildings: u64,
    /// Log lines as text for people or as one JSON object per line for a log pipeline.
    #[arg(long, env = "HEATFLEX_LOG_FORMAT", value_enum, default_value_t = LogFormat::Text)]
    log_format: LogFormat,
    /// Start the service's clock at this instant (RFC 3339) and let it run on from there, for
    /// demonstrations and tests of a chosen day: request expiry, the dispatch lead time and a
    /// measurement's age are judged by it (stored timestamps keep the system time).
    #[arg(long, env = "HEATFLEX_CLOCK_START")]
    clock_start: Option<chrono::DateTime<chrono::FixedOffset>>,
    /// With `--clock-start`: clock seconds per real second (1..720; 720 runs a day in two
    /// minutes). The clock's anchor is kept in the database, so a restart (or a replica) with the
    /// same start and speed carries on instead of jumping back to the start.
    #[arg(
        long,
        env = "HEATFLEX_CLOCK_SPEED",
        default_value_t = 1.0,
        requires = "clock_start"
    )]
    clock_speed: f64,
    /// Minutes a requested ISP must lie ahead of the FlexRequest, for the order and the dispatch.
    #[arg(long, env = "HEATFLEX_DISPATCH_LEAD_MINUTES", default_value_t = 15, value_parser = clap::value_parser!(i64).range(0..=1440))]
    dispatch_lead_minutes: i64,
    /// Requests a second one account may send to the JSON API (a token bucket per account).
    #[arg(long, env = "HEATFLEX_ACCOUNT_REQUESTS_PER_SECOND", default_value_t = crate::config::DEFAULT_ACCOUNT_REQUESTS.per_second)]
    account_requests_per_second: f64,
    /// ... and the burst it may send at once.
    #[arg(long, env = "HEATFLEX_ACCOUNT_REQUESTS_BURST", default_value_t = crate::config::DEFAULT_ACCOUNT_REQUESTS.burst)]
    account_requests_burst: f64,
    /// Requests a second one house gateway may send (a token bucket per gateway token, not
    /// charged to its account's).
    #[arg(long, env = "HEATFLEX_GATEWAY_REQUESTS_PER_SECOND", default_value_t = crate::config::DEFAULT_GATEWAY_REQUESTS.per_second)]
    gateway_requests_per_second: f64,
    /// ... and the burst it may send at once.
    #[arg(long, env = "HEATFLEX_GATEWAY_REQUESTS_BURST", default_value_t = crate::config::DEFAULT_GATEWAY_REQUESTS.burst)]
    gateway_requests_burst: f64,
    /// Simulating requests (FlexRequests, D-prognoses, pictures) of one account running at once
    /// (default: four per core).
    #[arg(long, env = "HEATFLEX_SIMULATIONS_PER_ACCOUNT", value_parser = clap::value_parser!(u64).range(1..=1024))]
    simulations_per_account: Option<u64>,
    /// ... and waiting behind them before the next gets 503.
    #[arg(long, env = "HEATFLEX_SIMULATION_QUEUE_PER_ACCOUNT", default_value_t = 4, value_parser = clap::value_parser!(u64).range(0..=1024))]
    simulation_queue_per_account: u64,
    /// Days a building's meter intervals and state samples are kept (0: for ever).
    #[arg(long, env = "HEATFLEX_HISTORY_RETENTION_DAYS", default_value_t = 3 * 365 + 1, value_parser = clap::value_parser!(u32).range(0..=36_600))]
    history_retention_days: u32,
    /// How long (ms) an account that ran simulation keeps a core in reserve: no other account
    /// takes the last free core from it meanwhile (0: cores go to whoever waits).
    #[arg(long, env = "HEATFLEX_CORE_RESERVE_MS", default_value_t = 500, value_parser = clap::value_parser!(u64).range(0..=60_000))]
    core_reserve_ms: u64,
    /// Twins' warmed-up start states kept per process (about 1 kB each; one per building and day
    /// planned for).
    #[arg(long, env = "HEATFLEX_TWIN_CACHE_STARTS", default_value_t = 16_384, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    twin_cache_starts: u64,
    /// Twins' baseline runs kept per process (a few kB each).
    #[arg(long, env = "HEATFLEX_TWIN_CACHE_BASELINES", default_value_t = 512, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    twin_cache_baselines: u64,
    /// Twins' fork points (options' shared runs) kept per process (up to about 40 kB each).
    #[arg(long, env = "HEATFLEX_TWIN_CACHE_FORKS", default_value_t = 128, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    twin_cache_forks: u64,
    /// Houses whose candidate options for a request are kept per process, so that a repeated
    /// request runs nothing again (about 65 kB each; a congestion point needs one per house).
    #[arg(long, env = "HEATFLEX_TWIN_CACHE_OPTIONS", default_value_t = 512, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    twin_cache_options: u64,
    /// Whether twins' day starts are persisted in the database, and the next day's warm-up starts
    /// from the latest one (`false`: every process warms each day up in full).
    #[arg(long, env = "HEATFLEX_PERSIST_DAY_STARTS", default_value_t = true, action = clap::ArgAction::Set)]
    persist_day_starts: bool,
    /// Run the day-ahead at this local time (HH:MM, in each DSO's market time zone): every
    /// congestion point bound to a DSO gets its buildings' summed D-Prognosis for the DSO's next
    /// local day over UFTP, once across replicas. Needs UFTP (`--uftp-domain`).
    #[arg(long, env = "HEATFLEX_DAY_AHEAD_AT", value_parser = parse_local_time)]
    day_ahead_at: Option<chrono::NaiveTime>,
    /// The most buildings of one congestion point a FlexRequest simulates.
    #[arg(long, env = "HEATFLEX_MAX_BUILDINGS_PER_POINT", default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    max_buildings_per_point: u64,
    /// The most buildings of one congestion point simulated together in one batch (1: house by
    /// house).
    #[arg(long, env = "HEATFLEX_POINT_BATCH_BUILDINGS", default_value_t = 32, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    point_batch_buildings: u64,
    /// The most building-days × controllers of one evaluation job.
    #[arg(long, env = "HEATFLEX_MAX_EVALUATION_SIZE", default_value_t = 1_820_000, value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    max_evaluation_size: u64,
    /// Evaluation jobs one account may have queued or running at once.
    #[arg(long, env = "HEATFLEX_MAX_JOBS_PER_ACCOUNT", default_value_t = 4, value_parser = clap::value_parser!(u64).range(1..=1000))]
    max_jobs_per_account: u64,
}

/// `HH:MM`, a local time of day.
fn parse_local_time(text: &str) -> Result<chrono::NaiveTime, String> {
    chrono::NaiveTime::parse_from_str(text, "%H:%M")
        .map_err(|_| format!("`{text}` is not a local time HH:MM such as 14:00"))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum LogFormat {
    Text,
    Json,
}

impl ServeArgs {
    fn uftp(&self) -> anyhow::Result<Option<crate::uftp::agent::UftpSettings>> {
        let key_text =
            match (&self.uftp_signing_key, &self.uftp_signing_key_file) {
                (Some(k), _) => Some(k.clone()),
                (None, Some(path)) => Some(std::fs::read_to_string(path).map_err(|e| {
                    anyhow::anyhow!("--uftp-signing-key-file {}: {e}", path.display())
                })?),
                (None, None) => None,
            };
        match (&self.uftp_domain, key_text) {
            (None, None) => Ok(None),
            (None, Some(_)) => anyhow::bail!("a UFTP signing key needs --uftp-domain"),
            (Some(_), None) => anyhow::bail!("--uftp-domain needs a signing key"),
            (Some(domain), Some(key)) => {
                if !crate::domain::is_domain(domain) {
                    anyhow::bail!(
                        "--uftp-domain `{domain}` is not an Internet domain (lower case, dotted)"
                    );
                }
                let signing_key = crate::domain::keys::PrivateKey::from_base64(&key)
                    .map_err(|e| anyhow::anyhow!("UFTP signing key: {e}"))?;
                Ok(Some(crate::uftp::agent::UftpSettings {
                    domain: domain.clone(),
                    signing_key,
                    retry: Default::default(),
                    rate_limit: crate::uftp::agent::DEFAULT_RATE_LIMIT,
                    timestamp_window: std::time::Duration::from_secs(
                        60 * self.uftp_timestamp_window_minutes,
                    ),
                    lease: std::time::Duration::from_secs(self.uftp_lease_seconds),
                }))
            }
        }
    }
}

#[derive(Debug, clap::Args)]
struct EvaluateArgs {
    /// Controllers to evaluate, comma-separated (default: rbc and every shipped policy); the
    /// optima `optimum-cost` and `optimum-energy` and the MPCs `mpc` and `mpc-energy` only when
    /// named (not with `--buildings`).
    #[arg(long, value_delimiter = ',')]
    controllers: Vec<String>,
    /// The house: a TOML file (or `.json`) of parameters under the names of the API's building
    /// `parameters` (see docs/model.md); default the study's house.
    #[arg(long, value_name = "FILE.toml", conflicts_with = "buildings")]
    building: Option<PathBuf>,
    /// A portfolio: many houses (a JSON array, or TOML `[[building]]` tables, of what
    /// `--building` takes, each with an optional `name`), every controller's seasons of all of
    /// them run in step with one policy call per control step; writes `portfolio.csv` and
    /// `portfolio.json` (KPIs per building and controller).
    #[arg(long, value_name = "FILE.json")]
    buildings: Option<PathBuf>,
    /// Threads a portfolio is split over (default: the machine's cores).
    #[arg(long, requires = "buildings")]
    threads: Option<usize>,
    /// One house parameter, after the file (repeatable), e.g. `--param tank_volume_m3=0.5`.
    #[arg(long = "param", value_name = "NAME=VALUE")]
    params: Vec<String>,
    #[arg(long, default_value = "2024-01-01")]
    start: NaiveDate,
    #[arg(long, default_value = "2024-04-01")]
    end: NaiveDate,
    /// Output folder (created).
    #[arg(long, default_value = "evaluation-out")]
    out: PathBuf,
    #[arg(long, env = "HEATFLEX_POLICIES")]
    policies: Option<PathBuf>,
}

#[derive(Debug, Subcommand)]
enum ReportCommand {
    /// Every shipped policy against the RBC over a season (the markdown of docs/policies.md).
    Policies(PoliciesReportArgs),
    /// The controllers that answer requests (the RBC, the flexibility policies, the MPC)
    /// answering the study's daily window over a season without and with the delivery guard (the
    /// table of docs/results.md).
    Guard(GuardReportArgs),
}

#[derive(Debug, clap::Args)]
struct GuardReportArgs {
    #[command(flatten)]
    report: PoliciesReportArgs,
    /// The controllers to compare (comma-separated); default every one that answers requests:
    /// `rbc`, the flexibility policies, `mpc-energy` and `mpc` (each MPC row plans three
    /// seasons, minutes each).
    #[arg(long, value_delimiter = ',')]
    controllers: Option<Vec<String>>,
}

#[derive(Debug, clap::Args)]
struct PoliciesReportArgs {
    #[arg(long, default_value = "2024-01-01")]
    start: NaiveDate,
    #[arg(long, default_value = "2024-04-01")]
    end: NaiveDate,
    /// Write the markdown here instead of standard output.
    #[arg(long, value_name = "FILE.md")]
    out: Option<PathBuf>,
    #[arg(long, env = "HEATFLEX_POLICIES")]
    policies: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum FlexScheduleArg {
    None,
    Study,
}

#[derive(Debug, clap::Args)]
struct SimulateArgs {
    /// The house: a TOML file (or `.json`) of parameters under the names of the API's building
    /// `parameters` (see docs/model.md); default the study's house.
    #[arg(long, value_name = "FILE.toml")]
    building: Option<PathBuf>,
    /// One house parameter, after the file (repeatable), e.g. `--param tank_volume_m3=0.5`.
    #[arg(long = "param", value_name = "NAME=VALUE")]
    params: Vec<String>,
    /// Controller to run: `rbc`, a shipped policy (`comfort`, `economy`, `environment`,
    /// `comfort-flex`, `economy-flex`, `environment-flex`), a perfect-foresight optimum
    /// (`optimum-cost`, `optimum-energy`; solved for the house and period first) or an MPC
    /// (`mpc`, `mpc-energy`).
    #[arg(long, default_value = "rbc")]
    controller: String,
    /// Flexibility requests to answer: `study` = every day 15:00–22:00 at most 500 Wh per hour,
    /// against the D-prognosis of the same controller's run without requests.
    #[arg(long, value_enum, default_value = "none")]
    flex_schedule: FlexScheduleArg,
    /// Folder of the shipped policies (with manifest.json); by default `policies/` is searched
    /// in the working directory and above the executable.
    #[arg(long, env = "HEATFLEX_POLICIES")]
    policies: Option<PathBuf>,
    /// First day (YYYY-MM-DD, simulation calendar UTC+01:00).
    #[arg(long, default_value = "2024-01-01")]
    start: NaiveDate,
    /// Day after the last one (exclusive).
    #[arg(long, default_value = "2024-04-01")]
    end: NaiveDate,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
    /// Write one CSV row per control step to this file.
    #[arg(long, value_name = "FILE.csv")]
    trace: Option<PathBuf>,
    /// Plant to simulate: `native` (the Rust model) or `fmu:PATH` (an FMI 2.0 co-simulation
    /// FMU stepped through FMPy).
    #[arg(long, default_value = "native")]
    plant: String,
    /// Variable map (TOML) naming the FMU's variables for the plant's inputs and measurements;
    /// without it the heatflex FMU's own names are used.
    #[arg(long, value_name = "MAP.toml")]
    fmu_map: Option<PathBuf>,
    /// Read the data files from this folder (laid out as the project's `data/`) instead of the
    /// copies built into the binary.
    #[arg(long, env = "HEATFLEX_DATA_DIR")]
    data_dir: Option<PathBuf>,
}

/// Entry point: parses the arguments, runs, and turns every failure into a one-line reason.
pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            // --help and --version
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            let text = e.to_string();
            let line = text.lines().next().unwrap_or("invalid arguments");
            eprintln!("{line}");
            return ExitCode::from(2);
        }
    };
    match execute(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

fn one_line(e: &anyhow::Error) -> String {
    e.chain()
        .map(|c| c.to_string())
        .collect::<Vec<_>>()
        .join(": ")
        .replace('\n', " ")
}

fn load_data(dir: Option<&PathBuf>) -> anyhow::Result<Dataset> {
    Ok(match dir {
        Some(dir) => Dataset::from_dir(dir)?,
        None => Dataset::embedded()?,
    })
}

fn execute(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Serve(args) => serve(*args),
        Command::Keys(KeysCommand::Generate) => {
            let key = crate::domain::keys::PrivateKey::generate();
            println!("public_key = \"{}\"", key.public().to_base64());
            println!("private_key = \"{}\"", key.to_base64());
            Ok(())
        }
        Command::Evaluate(args) => evaluate_season(args),
        Command::Calibrate(args) => crate::calibration_cli::calibrate(args),
        Command::SyntheticHouse(args) => crate::calibration_cli::synthetic_house(args),
        Command::EmulateHouse(args) => crate::emulate_cli::emulate_house(args),
        Command::Openapi => {
            println!("{}", crate::startup::openapi_json());
            Ok(())
        }
        Command::Report(ReportCommand::Policies(args)) => report_policies(args),
        Command::Report(ReportCommand::Guard(args)) => report_guard(args),
        Command::Simulate(args) => simulate_period(args),
        Command::Accounts(command) => crate::access_cli::accounts(command),
        Command::Tokens(command) => crate::access_cli::tokens_command(command),
        Command::Migrate(db) => crate::access_cli::migrate(db),
    }
}

/// `heatflex serve`: the settings tree from the flags, then the application until stopped.
fn serve(args: ServeArgs) -> anyhow::Result<()> {
    let logs = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,tower_http=info".into()),
        )
        .with_writer(std::io::stderr);
    match args.log_format {
        LogFormat::Text => logs.init(),
        LogFormat::Json => logs.json().flatten_event(true).init(),
    }
    let uftp = args.uftp()?;
    if args.day_ahead_at.is_some() && uftp.is_none() {
        anyhow::bail!(
            "--day-ahead-at sends the D-Prognoses over UFTP: it needs --uftp-domain and a signing key"
        );
    }
    let participants = match &args.participants {
        Some(path) => crate::uftp::agent::read_participants(path)?,
        None => Vec::new(),
    };
    let settings = crate::config::Settings {
        bind: args.bind,
        policies: args.policies,
        limits: crate::config::Limits {
            body_limit_bytes: args.body_limit,
            account_requests: crate::http::rate_limit::RateLimit {
                per_second: args.account_requests_per_second,
                burst: args.account_requests_burst,
            },
            gateway_requests: crate::http::rate_limit::RateLimit {
                per_second: args.gateway_requests_per_second,
                burst: args.gateway_requests_burst,
            },
        },
        uftp,
        participants,
        admin_token_file: args.admin_token_file,
        ..crate::config::Settings::new(args.db)
    };
    if !(1.0..=crate::domain::clock::MAX_SPEED).contains(&args.clock_speed) {
        anyhow::bail!(
            "--clock-speed {} is outside 1..{}",
            args.clock_speed,
            crate::domain::clock::MAX_SPEED
        );
    }
    let clock_request = args.clock_start.map(|start| crate::config::ClockRequest {
        start: start.with_timezone(&chrono::Utc),
        speed: args.clock_speed,
    });
    let clock = crate::domain::Clock::system();
    let settings = crate::config::Settings {
        service: crate::service::ServiceSettings {
            clock,
            dispatch_lead_minutes: args.dispatch_lead_minutes,
            admission: crate::service::AdmissionSettings {
                per_account: args
                    .simulations_per_account
                    .map_or(settings.service.admission.per_account, |n| n as usize),
                queued_per_account: args.simulation_queue_per_account as usize,
                keep_core_for: std::time::Duration::from_millis(args.core_reserve_ms),
                ..settings.service.admission
            },
            max_buildings_per_point: args.max_buildings_per_point as usize,
            point_batch_buildings: args.point_batch_buildings as usize,
            max_evaluation_size: args.max_evaluation_size as usize,
            max_jobs_per_account: args.max_jobs_per_account as usize,
            history_retention_days: (args.history_retention_days > 0)
                .then_some(args.history_retention_days),
            persist_day_starts: args.persist_day_starts,
            day_ahead_at: args.day_ahead_at,
            twin_cache: crate::flex::twin::TwinCacheSizes {
                starts: args.twin_cache_starts as usize,
                baselines: args.twin_cache_baselines as usize,
                forks: args.twin_cache_forks as usize,
                options: args.twin_cache_options as usize,
            },
            jobs: crate::service::JobSettings {
                lease: std::time::Duration::from_secs(args.job_lease_seconds),
                poll: std::time::Duration::from_secs(args.job_poll_seconds),
                workers: args.evaluation_workers as usize,
                threads: args.evaluation_threads.map(|n| n as usize),
                portfolio_shard_buildings: args.portfolio_shard_buildings as usize,
                ..settings.service.jobs
            },
            ..settings.service
        },
        clock_request,
        ..settings
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async move {
        let app = crate::startup::Application::build(settings).await?;
        let bind = app.settings.bind;
        let listener = tokio::net::TcpListener::bind(bind)
            .await
            .map_err(|e| anyhow::anyhow!("cannot listen on {bind}: {e}"))?;
        tracing::info!(address = %listener.local_addr()?, db = %app.settings.database, "heatflex listening");
        app.run_until_stopped(listener, crate::startup::shutdown_signal())
            .await
    })
}

/// A progress bar on standard error: `fraction` done of 1.
fn progress_bar(fraction: f64) {
    let filled = (fraction.clamp(0.0, 1.0) * 30.0).round() as usize;
    eprint!(
        "\r[{}{}] {:>3.0} %",
        "#".repeat(filled),
        " ".repeat(30 - filled),
        fraction * 100.0
    );
}

/// The controllers `--controllers` names (checked), or all of them.
fn chosen_controllers(controllers: &Controllers, asked: &[String]) -> anyhow::Result<Vec<String>> {
    let names = if asked.is_empty() {
        controllers.available()
    } else {
        asked.to_vec()
    };
    for n in &names {
        controllers.runs_controller(n)?;
    }
    Ok(names)
}

/// `heatflex evaluate --buildings FILE`: a portfolio's seasons written to a folder.
fn evaluate_portfolio_cmd(args: &EvaluateArgs, file: &std::path::Path) -> anyhow::Result<()> {
    let buildings = crate::house_file::house_list(file, &args.params)?;
    let controllers = Controllers::discover(args.policies.as_deref())?;
    let names = chosen_controllers(&controllers, &args.controllers)?;
    if let Some(solved) = names.iter().find(|n| Controllers::solved_per_run(n)) {
        anyhow::bail!(
            "--controllers {solved}: the optima and the MPCs are solved house by house, evaluate them without --buildings"
        );
    }
    let threads = match args.threads {
        Some(0) => anyhow::bail!("--threads must be at least 1"),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, usize::from),
    };
    let data = Dataset::embedded()?;
    let spec = crate::portfolio::PortfolioSpec {
        buildings,
        controllers: names,
        start: args.start,
        end: args.end,
        threads,
    };
    let started = std::time::Instant::now();
    let rows = crate::portfolio::evaluate_portfolio_watched(
        &data,
        &controllers,
        &spec,
        std::time::Duration::from_millis(200),
        |fraction| {
            progress_bar(fraction);
            std::ops::ControlFlow::Continue(())
        },
    )?;
    let wall_s = started.elapsed().as_secs_f64();
    progress_bar(1.0);
    eprintln!();
    std::fs::create_dir_all(&args.out)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", args.out.display()))?;
    for (name, text) in [
        ("portfolio.csv", crate::portfolio::portfolio_csv(&rows)),
        ("portfolio.json", serde_json::to_string_pretty(&rows)?),
    ] {
        let path = args.out.join(name);
        std::fs::write(&path, text)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    }
    let seasons = rows.len();
    println!(
        "{seasons} building-seasons ({} buildings x {} controllers, {} .. {}) in {wall_s:.2} s on {} threads: {:.0} building-seasons per minute; written to {}",
        spec.buildings.len(),
        spec.controllers.len(),
        args.start,
        args.end,
        spec.threads.min(spec.buildings.len()),
        seasons as f64 / wall_s * 60.0,
        args.out.display()
    );
    Ok(())
}

/// `heatflex evaluate`: a season evaluation written to a folder.
fn evaluate_season(args: EvaluateArgs) -> anyhow::Result<()> {
    if let Some(file) = &args.buildings {
        return evaluate_portfolio_cmd(&args, file);
    }
    // The house first: a bad parameter is refused before anything is loaded.
    let params = crate::house_file::house_params(args.building.as_deref(), &args.params)?;
    let controllers = Controllers::discover(args.policies.as_deref())?;
    let names = chosen_controllers(&controllers, &args.controllers)?;
    let data = Dataset::embedded()?;
    let spec = evaluation::EvaluationSpec {
        policies: names,
        start: args.start,
        end: args.end,
        window: evaluation::DailyWindow::STUDY,
        params,
    };
    let results = evaluation::evaluate(&data, &controllers, &spec, |f| {
        progress_bar(f);
        true
    })?;
    eprintln!();
    std::fs::create_dir_all(&args.out)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", args.out.display()))?;
    let command = format!(
        "heatflex evaluate --start {} --end {}",
        args.start, args.end
    );
    let files = [
        ("report.md", results.markdown(&command)),
        ("kpis.csv", results.kpi_csv()),
        ("days.csv", results.days_csv()),
        ("results.json", serde_json::to_string_pretty(&results)?),
    ];
    for (name, text) in files {
        let path = args.out.join(name);
        std::fs::write(&path, text)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    }
    for plot in plots::PLOTS {
        for (ext, format) in [("svg", plots::Format::Svg), ("png", plots::Format::Png)] {
            let bytes = plots::render(&results, plot, format).map_err(anyhow::Error::msg)?;
            let path = args.out.join(format!("{plot}.{ext}"));
            std::fs::write(&path, bytes)
                .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
        }
    }
    println!("{}", args.out.join("report.md").display());
    Ok(())
}

/// `heatflex report policies`: docs/policies.md.
fn report_policies(args: PoliciesReportArgs) -> anyhow::Result<()> {
    let controllers = Controllers::discover(args.policies.as_deref())?;
    let data = Dataset::embedded()?;
    let cols = report::columns(&data, &controllers, args.start, args.end)?;
    let sweep = report::offset_sweep(&data, args.start, args.end)?;
    let optima = report::optimum_columns(&data, &controllers, args.start, args.end)?;
    let command = format!(
        "heatflex report policies --start {} --end {}{}",
        args.start,
        args.end,
        if args.out.is_some() {
            " --out docs/policies.md"
        } else {
            ""
        }
    );
    let text = report::markdown(
        &cols,
        &sweep,
        &optima,
        &controllers,
        args.start,
        args.end,
        &command,
    );
    match &args.out {
        Some(path) => std::fs::write(path, text)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?,
        None => print!("{text}"),
    }
    Ok(())
}

/// `heatflex report guard`: the delivery guard over a season, as Markdown.
fn report_guard(args: GuardReportArgs) -> anyhow::Result<()> {
    let GuardReportArgs {
        report: args,
        controllers: chosen,
    } = args;
    let controllers = Controllers::discover(args.policies.as_deref())?;
    let data = Dataset::embedded()?;
    let answering = controllers.answering();
    let policies = match chosen {
        Some(list) => {
            if let Some(bad) = list.iter().find(|c| !answering.contains(c)) {
                anyhow::bail!(
                    "--controllers: `{bad}` does not answer requests (those that do: {})",
                    answering.join(", ")
                );
            }
            list
        }
        None => answering,
    };
    let spec = evaluation::EvaluationSpec {
        policies,
        start: args.start,
        end: args.end,
        window: evaluation::DailyWindow::STUDY,
        params: HouseParams::default(),
    };
    let rows = crate::guard_evaluation::compare(
        &data,
        &controllers,
        &spec,
        heatflex_env::GuardSettings::default(),
    )?;
    let command = format!(
        "heatflex report guard --start {} --end {}",
        args.start, args.end
    );
    let text = crate::guard_evaluation::markdown(&rows, &spec, &command);
    match &args.out {
        Some(path) => std::fs::write(path, text)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?,
        None => print!("{text}"),
    }
    Ok(())
}

/// `heatflex simulate`: one controller over a period, as a table or JSON, with a trace.
fn simulate_period(args: SimulateArgs) -> anyhow::Result<()> {
    let plant = PlantSpec::parse(&args.plant, args.fmu_map)?;
    let controllers = Controllers::discover(args.policies.as_deref())?;
    let data = load_data(args.data_dir.as_ref())?;
    let req = SimulationRequest {
        controller: args.controller,
        plant,
        flex_schedule: match args.flex_schedule {
            FlexScheduleArg::None => FlexSchedule::None,
            FlexScheduleArg::Study => FlexSchedule::Study,
        },
        start: args.start,
        end: args.end,
        params: crate::house_file::house_params(args.building.as_deref(), &args.params)?,
        keep_trace: args.trace.is_some(),
    };
    let report = simulate(&data, &controllers, &req)?;
    if let Some(path) = &args.trace {
        let file = std::fs::File::create(path)
            .map_err(|e| anyhow::anyhow!("cannot write trace {}: {e}", path.display()))?;
        let mut out = std::io::BufWriter::new(file);
        write_trace_csv(&report.outcome.trace, &mut out)
            .and_then(|_| out.flush())
            .map_err(|e| anyhow::anyhow!("cannot write trace {}: {e}", path.display()))?;
    }
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    if args.json {
        serde_json::to_writer_pretty(&mut out, &report)?;
        writeln!(out)?;
    } else {
        write_table(&report, &mut out)?;
    }
    Ok(())
}

fn write_table(r: &SimulationReport, out: &mut dyn Write) -> std::io::Result<()> {
    let k = &r.outcome.kpis;
    writeln!(
        out,
        "controller {} on the {} plant, {} .. {} ({} control steps)",
        r.controller, r.plant, r.start, r.end, r.outcome.control_steps
    )?;
    let rows: [(&str, f64, &str); 17] = [
        (
            "average setpoint deviation (signed)",
            k.avg_setpoint_deviation_k,
            "K",
        ),
        (
            "mean absolute setpoint deviation",
            k.avg_abs_setpoint_deviation_k,
            "K",
        ),
        ("90 % central range", k.central_range_90_k, "K"),
        ("indoor mean", k.indoor_mean_c, "degC"),
        ("indoor min", k.indoor_min_c, "degC"),
        ("time in 20-22 degC", k.time_in_band_share * 100.0, "%"),
        ("total cost", k.total_cost_sek, "SEK"),
        ("effective rate", k.effective_rate_sek_per_kwh, "SEK/kWh"),
        ("total electricity", k.total_electricity_kwh, "kWh"),
        ("CO2", k.co2_kg, "kg"),
        ("effective CO2", k.effective_co2_g_per_kwh, "g/kWh"),
        ("tdis_tot", k.tdis_tot_kh, "K h"),
        ("ener_tot", k.ener_tot_kwh_per_m2, "kWh/m2"),
        ("pele_tot", k.pele_tot_kw, "kW"),
        ("heat delivered", k.heat_delivered_kwh, "kWh"),
        ("seasonal COP", k.seasonal_cop, "-"),
        ("pump electricity", k.pump_electricity_kwh, "kWh"),
    ];
    for (name, value, unit) in rows {
        writeln!(out, "  {name:<36} {value:>12.3} {unit}")?;
    }
    if let (Some(rate), Some(kwh)) = (k.flex_response_rate, k.flex_activated_kwh) {
        writeln!(
            out,
            "  {:<36} {:>12.3} %",
            "flex response rate",
            rate * 100.0
        )?;
        writeln!(out, "  {:<36} {:>12.3} kWh", "flex activated", kwh)?;
    }
    Ok(())
}
