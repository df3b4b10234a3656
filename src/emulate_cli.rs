//! `heatflex emulate-house`: a real house for operation tests and demonstrations. Its plant has
//! its own parameters (a file, which may differ from its twin's) and noisy sensors; it follows
//! the server's clock, sends telemetry every control step through the gateway API, runs the
//! plan's instruction for the step when it has one and its own heating curve (the rule) when it
//! has none, when the plan has run out, or when no plan came for the heartbeat timeout; and it
//! refuses instructions on request. It knows the server only through HTTP.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, anyhow};
use chrono::{DateTime, Duration, Utc};
use heatflex_env::{Action, Controller, Period, Rbc, RunOptions, RunState};
use heatflex_house::{CompressorTimers, Dataset, NativePlant, calendar};
use serde_json::{Value, json};

/// `heatflex emulate-house`.
#[derive(Debug, clap::Args)]
pub struct EmulateArgs {
    /// The house's own parameters (TOML or JSON, the names of the API's `parameters`).
    #[arg(long)]
    building: Option<PathBuf>,
    /// The heatflex building it is the gateway of.
    #[arg(long)]
    building_id: String,
    /// A file holding the gateway token (or `HEATFLEX_GATEWAY_TOKEN`): never on the command line.
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// The heatflex server.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    server: String,
    /// Refuse every instruction (reported `REJECTED`) and run the house's own curve.
    #[arg(long)]
    refuse: bool,
    /// The compressor's minimum run time once started (s): the emulated heat pump keeps it and
    /// registers it, as a real one's controller would.
    #[arg(long, default_value_t = 0)]
    min_on_s: i64,
    /// The compressor's minimum standstill once stopped (s), kept and registered likewise.
    #[arg(long, default_value_t = 0)]
    min_off_s: i64,
    /// Standard deviation of the indoor sensor's noise (K); the tank's is three times it.
    #[arg(long, default_value_t = 0.1)]
    sensor_noise_k: f64,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Stop when the server's clock reaches this instant (default: run until stopped).
    #[arg(long)]
    until: Option<DateTime<chrono::FixedOffset>>,
    /// Write one CSV row per control step (time, indoor, tank, power, mode, instruction, and
    /// whether the server acknowledged the step's telemetry).
    #[arg(long)]
    log: Option<PathBuf>,
}

/// Days the plant runs on its own curve before it starts reporting, to reach a realistic state.
const WARMUP_DAYS: i64 = 3;
const STEP_S: i64 = heatflex_env::period::CONTROL_STEP_S as i64;

/// One instruction the emulator may run: its id, time and action.
#[derive(Debug, Clone)]
struct Step {
    id: String,
    at: DateTime<Utc>,
    action: Action,
}

/// The latest plan: its instructions, until when it holds, and when it came (clock time).
#[derive(Debug, Default)]
struct Held {
    steps: Vec<Step>,
    valid_until: Option<DateTime<Utc>>,
    heartbeat_s: i64,
    received: Option<DateTime<Utc>>,
}

impl Held {
    fn take(&mut self, plan: &Value, now: DateTime<Utc>) -> anyhow::Result<()> {
        let time = |v: &Value| -> anyhow::Result<DateTime<Utc>> {
            Ok(v.as_str().context("a time")?.parse()?)
        };
        self.steps = plan["instructions"]
            .as_array()
            .context("a plan has instructions")?
            .iter()
            .map(|i| {
                let offset = i["curve_offset_steps"]
                    .as_i64()
                    .context("curve_offset_steps")?;
                let pump = i["pump_modulation"].as_f64().context("pump_modulation")?;
                Ok(Step {
                    id: i["id"].as_str().context("id")?.to_owned(),
                    at: time(&i["execution_time"])?,
                    action: Action::from_offset_and_tenths(
                        offset as i32,
                        (pump * 10.0).round() as u8,
                    )?,
                })
            })
            .collect::<anyhow::Result<_>>()?;
        self.valid_until = Some(time(&plan["valid_until"])?);
        self.heartbeat_s = plan["heartbeat_timeout_s"].as_i64().unwrap_or(600);
        self.received = Some(now);
        Ok(())
    }

    /// The instruction for the step starting at `at`, if the plan still holds then.
    fn step_at(&self, at: DateTime<Utc>) -> Option<&Step> {
        let fresh = self
            .received
            .is_some_and(|r| at - r < Duration::seconds(self.heartbeat_s));
        let valid = self.valid_until.is_some_and(|v| at < v);
        (fresh && valid)
            .then(|| self.steps.iter().find(|s| s.at == at))
            .flatten()
    }
}

/// The house's controller: the instruction of the step when it runs one, else its own rule.
struct House {
    own: Rbc,
    instructed: Option<Action>,
}

impl Controller for House {
    fn name(&self) -> &str {
        "house"
    }

    fn act(
        &mut self,
        observation: &heatflex_env::Observation,
    ) -> Result<Action, heatflex_env::ControllerError> {
        // The rule sees every step, so it picks up where it stands when control comes back.
        let own = self.own.act(observation)?;
        Ok(self.instructed.unwrap_or(own))
    }
}

/// Gaussian noise from a seeded generator (xorshift64* and Box–Muller): reproducible sensors.
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    fn normal(&mut self, sd: f64) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        sd * (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

fn token(args: &EmulateArgs) -> anyhow::Result<String> {
    let text = match (&args.token_file, std::env::var("HEATFLEX_GATEWAY_TOKEN")) {
        (Some(path), _) => std::fs::read_to_string(path)
            .with_context(|| format!("--token-file {}", path.display()))?,
        (None, Ok(t)) => t,
        (None, Err(_)) => {
            anyhow::bail!("a gateway token is needed: --token-file FILE or HEATFLEX_GATEWAY_TOKEN")
        }
    };
    Ok(text.trim().to_owned())
}

pub fn emulate_house(args: EmulateArgs) -> anyhow::Result<()> {
    let params = crate::house_file::house_params(args.building.as_deref(), &[])?;
    let token = token(&args)?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(run(args, params, token))
}

async fn run(
    args: EmulateArgs,
    params: heatflex_house::HouseParams,
    token: String,
) -> anyhow::Result<()> {
    let mut headers = reqwest::header::HeaderMap::new();
    headers.insert(
        reqwest::header::AUTHORIZATION,
        format!("Bearer {token}").parse()?,
    );
    let http = reqwest::Client::builder()
        .default_headers(headers)
        .timeout(std::time::Duration::from_secs(10))
        .build()?;
    let base = args.server.trim_end_matches('/').to_owned();
    let health: Value = http
        .get(format!("{base}/health"))
        .send()
        .await
        .with_context(|| format!("the server at {base}"))?
        .json()
        .await?;
    // The server's clock as the emulator follows it: read once, then run on at its speed.
    let clock = crate::domain::Clock::anchored(
        Utc::now(),
        health["clock"]
            .as_str()
            .context("the server's /health tells its clock")?
            .parse()?,
        health["clock_speed"].as_f64().unwrap_or(1.0),
    );
    let building = &args.building_id;
    let registration = json!({"accepts": {"curve_offset": true, "supply_setpoint": true,
                                          "sg_ready": true, "power_limit": true},
                              "min_on_s": args.min_on_s, "min_off_s": args.min_off_s,
                              "comfort_min_c": 19.0, "comfort_max_c": 23.0});
    let r = http
        .put(format!("{base}/v1/buildings/{building}/gateway"))
        .json(&registration)
        .send()
        .await?;
    if !r.status().is_success() {
        anyhow::bail!(
            "registering the gateway: {} {}",
            r.status(),
            r.text().await?
        );
    }

    // The plant on the simulation calendar of the clock's day, warmed up on its own curve.
    let start = clock.now();
    let tz = crate::domain::time::parse_time_zone("Europe/Stockholm").expect("a zone");
    let day = crate::domain::IspDay::new(start.with_timezone(&tz).date_naive(), tz, 900)
        .ok_or_else(|| anyhow!("no simulation day for {start}"))?;
    let sim_of = |t: DateTime<Utc>| calendar::seconds_of(t) - day.shift_days * 86_400;
    let instant_of = |sim_s: i64| day.instant_of(sim_s);
    let first_step = sim_of(start).div_euclid(STEP_S) * STEP_S + STEP_S;
    let data = Dataset::embedded()?;
    let signals = Arc::clone(&data.signals);
    let warm_start = (first_step - WARMUP_DAYS * 86_400).max(0);
    let mut plant = NativePlant::new(params, Arc::clone(&data.weather), warm_start as f64)?;
    plant.set_timers(CompressorTimers {
        min_on_s: args.min_on_s as f64,
        min_off_s: args.min_off_s as f64,
    });
    heatflex_env::run(
        &mut plant,
        &mut Rbc::default(),
        &signals,
        &params,
        Period::new(warm_start, first_step).map_err(anyhow::Error::msg)?,
        RunOptions::default(),
    )?;
    let end_s = match args.until {
        Some(t) => sim_of(t.with_timezone(&Utc)),
        None => first_step + 365 * 86_400,
    };
    let period =
        Period::new(first_step, end_s.max(first_step + STEP_S)).map_err(anyhow::Error::msg)?;
    let mut state = RunState::start(plant, &signals, &params, period, RunOptions::default())?;
    let mut house = House {
        own: Rbc::default(),
        instructed: None,
    };
    let mut noise = Noise(args.seed.max(1));
    let mut held = Held::default();
    let mut log = match &args.log {
        Some(path) => {
            let mut f = std::fs::File::create(path)?;
            use std::io::Write;
            writeln!(
                f,
                "time,indoor_c,tank_c,power_w,mode,instruction,acknowledged"
            )?;
            Some(f)
        }
        None => None,
    };
    let mut last_power_w = 0.0;
    while !state.is_done() {
        let step_s = first_step + state.steps_done() as i64 * STEP_S;
        let at = instant_of(step_s);
        tokio::time::sleep(clock.real_duration(at - clock.now())).await;
        // Telemetry of the state the step starts from, answered with the plan.
        let o = *state.observation();
        let step = held.step_at(at).cloned();
        let following = step.is_some() && !args.refuse;
        let sample = json!({
            "measured_at": at.to_rfc3339(),
            "indoor_c": ((o.temp_indoor + noise.normal(args.sensor_noise_k)) * 100.0).round() / 100.0,
            "tank_c": ((o.temp_tank + noise.normal(3.0 * args.sensor_noise_k)) * 100.0).round() / 100.0,
            "outdoor_c": (o.temp_outdoor * 10.0).round() / 10.0,
            "power_w": last_power_w,
            "mode": if following { "FOLLOWING" } else { "LOCAL" },
        });
        let mut acknowledged = false;
        match http
            .post(format!("{base}/v1/buildings/{building}/telemetry"))
            .json(&json!({ "samples": [sample] }))
            .send()
            .await
        {
            Ok(r) if r.status() == reqwest::StatusCode::OK => {
                acknowledged = true;
                // A plan that does not read is as good as none: the held one runs on.
                if let Ok(plan) = r.json::<Value>().await {
                    held.take(&plan, at)?;
                }
            }
            Ok(r) if r.status() == reqwest::StatusCode::NO_CONTENT => {
                acknowledged = true;
                held = Held::default();
            }
            Ok(r) => eprintln!("telemetry at {at}: {} {}", r.status(), r.text().await?),
            // The link is down: the held plan runs on until it expires or the heartbeat times out.
            Err(e) => eprintln!("telemetry at {at}: {e}"),
        }
        let step = held.step_at(at).cloned();
        house.instructed = match (&step, args.refuse) {
            (Some(s), false) => Some(s.action),
            _ => None,
        };
        if let Some(s) = &step {
            let (status, reason) = if args.refuse {
                ("REJECTED", Some("refused by the emulated house (--refuse)"))
            } else {
                ("ACCEPTED", None)
            };
            report(&http, &base, building, &s.id, status, reason).await;
        }
        state.advance(&mut house, state.steps_done() + 1)?;
        last_power_w = (state.observation().elec_demand * 1000.0).round();
        if let (Some(s), false) = (&step, args.refuse) {
            report(&http, &base, building, &s.id, "SUCCEEDED", None).await;
        }
        if let Some(f) = &mut log {
            use std::io::Write;
            let o = state.observation();
            writeln!(
                f,
                "{},{:.3},{:.3},{},{},{},{acknowledged}",
                at.to_rfc3339(),
                o.temp_indoor,
                o.temp_tank,
                last_power_w,
                if house.instructed.is_some() {
                    "FOLLOWING"
                } else {
                    "LOCAL"
                },
                step.as_ref().map_or("", |s| s.id.as_str())
            )?;
        }
    }
    Ok(())
}

/// Reports an instruction's status; a failure is told and the house goes on.
async fn report(
    http: &reqwest::Client,
    base: &str,
    building: &str,
    id: &str,
    status: &str,
    reason: Option<&str>,
) {
    let url = format!("{base}/v1/buildings/{building}/instructions/{id}/status");
    match http
        .post(url)
        .json(&json!({"status": status, "reason": reason}))
        .send()
        .await
    {
        Ok(r) if r.status().is_success() || r.status() == reqwest::StatusCode::CONFLICT => {}
        Ok(r) => eprintln!("status of {id}: {}", r.status()),
        Err(e) => eprintln!("status of {id}: {e}"),
    }
}
