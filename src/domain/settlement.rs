//! Settling an order's delivered flexibility, ISP by ISP, as UFTP's settle phase and USEF's rules
//! have it (`docs/settlement.md` has the sources):
//!
//! - the baseline B is the D-prognosis the order refers to, frozen when it was made;
//! - the ordered flexibility F is the order's ISP power (already scaled by its activation factor);
//! - the actual A is the ISP-average power from the building's history;
//! - delivered is the part of A − B in the direction of F, at most |F| (a move the other way earns
//!   nothing, over-delivery nothing more);
//! - the deficiency is how far A exceeds B + F in the congesting direction (single-sided: only
//!   using more of the congested capacity than agreed is penalised).
//!
//! Powers in W, positive = consumption (UFTP); energies in kWh; money in the order's currency,
//! rounded to 4 decimals as UFTP's CurrencyAmount.

use serde::{Deserialize, Serialize};

use super::records::{Disposition, FlexRequestIsp};

/// How an order's price is earned (a per-DSO contract setting).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PriceMode {
    /// The order's price (the option's × the activation factor), paid in full when the delivered
    /// energy share reaches the contract's threshold, else nothing (SWITCH, NODES/sthlmflex).
    #[default]
    LumpSum,
    /// A fee per delivered energy, capped at the ordered (USEF's illustrative P × Q).
    PerDelivered,
}

/// Which meter an order is settled on. heatflex's twin, D-prognoses and history count the heat
/// pump alone, so settlement is on the heat pump's sub-meter (UFTP allows plant sub-metering);
/// the setting states the boundary in each DSO's contract and in every settlement, and is where a
/// connection-level boundary would go once the connection's meter is in the history.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum MeterBoundary {
    #[default]
    HeatPump,
}

/// A DSO's settlement contract: what the AGR is paid for an order, what it pays back, and how
/// closely a DSO's statement must agree. Stored as JSON; a field a stored contract lacks takes
/// its default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Contract {
    pub meter_boundary: MeterBoundary,
    pub price_mode: PriceMode,
    /// `lump_sum`: the delivered energy share (0..1) at which the price is paid.
    pub delivery_threshold: f64,
    /// `per_delivered`: the fee per MWh delivered (the order's currency).
    pub fee_per_mwh: f64,
    /// The penalty per MWh of deficiency (0: none).
    pub penalty_per_mwh: f64,
    /// A DSO's FlexSettlement figure agrees with heatflex's within the larger of this share of
    /// the ISP's ordered power …
    pub tolerance_share: f64,
    /// … and this many watts.
    pub tolerance_floor_w: f64,
    /// The DSO's programme asks for a UFTP Metering message per connection (a building with an
    /// `ean` on one of its congestion points) and day, before settlement.
    pub metering_messages: bool,
    /// The ISP length of those messages (min): UFTP's is market-wide, PT15M in the Nordics.
    pub metering_isp_minutes: u32,
}

/// The NODES/sthlmflex threshold: an order delivered under 80 % of its energy earns nothing.
pub const DEFAULT_DELIVERY_THRESHOLD: f64 = 0.8;

impl Default for Contract {
    fn default() -> Self {
        Self {
            meter_boundary: MeterBoundary::HeatPump,
            price_mode: PriceMode::LumpSum,
            delivery_threshold: DEFAULT_DELIVERY_THRESHOLD,
            fee_per_mwh: 0.0,
            penalty_per_mwh: 0.0,
            tolerance_share: 0.05,
            tolerance_floor_w: 50.0,
            metering_messages: false,
            metering_isp_minutes: 15,
        }
    }
}

/// A contract setting out of its range, by field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct ContractError {
    pub field: &'static str,
    pub reason: String,
}

impl Contract {
    /// Checks the ranges: a threshold in 0..1, rates finite and not negative.
    pub fn checked(self) -> Result<Self, ContractError> {
        let bad = |field, reason: &str| ContractError {
            field,
            reason: reason.to_owned(),
        };
        if !(0.0..=1.0).contains(&self.delivery_threshold) {
            return Err(bad("delivery_threshold", "must be in 0..1"));
        }
        if !(0.0..=1.0).contains(&self.tolerance_share) {
            return Err(bad("tolerance_share", "must be in 0..1"));
        }
        if !matches!(self.metering_isp_minutes, 15 | 30 | 60) {
            return Err(bad(
                "metering_isp_minutes",
                "must be 15, 30 or 60 (the ISP lengths heatflex simulates)",
            ));
        }
        if !(0.0..=1e6).contains(&self.tolerance_floor_w) {
            return Err(bad("tolerance_floor_w", "must be in 0..1,000,000 W"));
        }
        for (field, v) in [
            ("fee_per_mwh", self.fee_per_mwh),
            ("penalty_per_mwh", self.penalty_per_mwh),
        ] {
            if !v.is_finite() || !(0.0..=1e7).contains(&v) {
                return Err(bad(field, "must be in 0..10,000,000 per MWh"));
            }
        }
        Ok(self)
    }
}

/// The flexibility delivered in an ISP: the part of `actual − baseline` in the direction of
/// `ordered`, capped at |ordered| (W).
pub fn delivered_w(actual_w: f64, baseline_w: f64, ordered_w: f64) -> f64 {
    let s = ordered_w.signum();
    s * (s * (actual_w - baseline_w)).clamp(0.0, ordered_w.abs())
}

/// How far `actual` exceeds `baseline + ordered` in the congesting direction `c` (+1: too much
/// consumption, −1: too little), W, never negative.
pub fn deficiency_w(actual_w: f64, baseline_w: f64, ordered_w: f64, c: f64) -> f64 {
    (c * (actual_w - (baseline_w + ordered_w))).max(0.0)
}

/// The congesting direction of a FlexRequest: +1 when its Requested ISPs ask for less
/// consumption (MaxPower ≤ 0, a congested feeder), −1 when they ask for more (MinPower ≥ 0, too
/// much generation). A request without a clear direction counts as +1, the usual case. The
/// option's pre-heating and rebound ISPs are judged in the same direction (heatflex's reading:
/// the specification does not spell them out).
pub fn congestion_direction(isps: &[FlexRequestIsp]) -> f64 {
    let requested: Vec<&FlexRequestIsp> = isps
        .iter()
        .filter(|i| i.disposition == Disposition::Requested)
        .collect();
    if !requested.is_empty()
        && requested
            .iter()
            .all(|i| i.min_power >= 0 && i.max_power > 0)
    {
        -1.0
    } else {
        1.0
    }
}

/// Where an ISP's actual power came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActualSource {
    /// Meter intervals (the heat pump's sub-meter) that tile the ISP.
    Meter,
    /// The gateway's state samples, each the mean power of the control step before it, one for
    /// every step of the ISP (used where no meter intervals tile it).
    Telemetry,
}

/// The length of the control step a state sample's power is the mean of (s).
pub const SAMPLE_STEP_S: i64 = 300;

/// A building's average power over `[start, start + isp_s)` (W) from its history: the meter
/// intervals that start in it, when they tile it exactly; else its samples' powers in
/// `(start, start + isp_s]`, when there is one for each control step; else `None`.
pub fn isp_average_power(
    intervals: &[super::history::StoredInterval],
    samples: &[super::measurement::Measurement],
    start: chrono::DateTime<chrono::Utc>,
    isp_s: i64,
) -> Option<(f64, ActualSource)> {
    let end = start + chrono::Duration::seconds(isp_s);
    let inside: Vec<_> = intervals
        .iter()
        .filter(|i| i.row.start >= start && i.row.start < end)
        .collect();
    let tiled = !inside.is_empty()
        && inside.iter().map(|i| i.interval_s).sum::<i64>() == isp_s
        && inside
            .iter()
            .all(|i| i.row.start + chrono::Duration::seconds(i.interval_s) <= end);
    if tiled {
        let kwh: f64 = inside.iter().map(|i| i.row.electricity_kwh).sum();
        return Some((kwh * 3.6e6 / isp_s as f64, ActualSource::Meter));
    }
    let powers: Vec<f64> = samples
        .iter()
        .filter(|s| s.measured_at > start && s.measured_at <= end)
        .filter_map(|s| s.power_w)
        .collect();
    (!powers.is_empty() && powers.len() as i64 * SAMPLE_STEP_S >= isp_s).then(|| {
        (
            powers.iter().sum::<f64>() / powers.len() as f64,
            ActualSource::Telemetry,
        )
    })
}

/// The ISP-average power (W) of each ISP of the day `[start, end)` ([`isp_average_power`]),
/// `None` where the history does not cover it. The intervals and samples are sorted by time; only
/// the day's are looked at.
pub fn day_isp_powers(
    intervals: &[super::history::StoredInterval],
    samples: &[super::measurement::Measurement],
    (start, end): (chrono::DateTime<chrono::Utc>, chrono::DateTime<chrono::Utc>),
    isp_s: i64,
) -> Vec<Option<f64>> {
    let lo = intervals.partition_point(|i| i.row.start < start);
    let hi = intervals.partition_point(|i| i.row.start < end);
    let s_lo = samples.partition_point(|s| s.measured_at <= start);
    let s_hi = samples.partition_point(|s| s.measured_at <= end);
    let (intervals, samples) = (&intervals[lo..hi], &samples[s_lo..s_hi]);
    let count = (end - start).num_seconds() / isp_s;
    (0..count)
        .map(|n| {
            isp_average_power(
                intervals,
                samples,
                start + chrono::Duration::seconds(n * isp_s),
                isp_s,
            )
            .map(|(w, _)| w)
        })
        .collect()
}

/// One ISP's inputs: B, F and A (W); `actual_w` is `None` where the history does not cover it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IspInput {
    pub start: i64,
    pub baseline_w: f64,
    pub ordered_w: f64,
    pub actual_w: Option<f64>,
}

/// One settled ISP (W).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SettledIsp {
    pub start: i64,
    pub baseline_w: f64,
    pub ordered_w: f64,
    pub actual_w: Option<f64>,
    /// 0 where the history does not cover the ISP.
    pub delivered_w: f64,
    /// 0 where the history does not cover the ISP.
    pub deficiency_w: f64,
}

/// An order settled.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Settlement {
    pub isps: Vec<SettledIsp>,
    pub ordered_kwh: f64,
    pub delivered_kwh: f64,
    /// Delivered over ordered energy (1 when nothing was ordered).
    pub delivered_energy_share: f64,
    pub deficiency_kwh: f64,
    pub price: f64,
    pub penalty: f64,
    /// `price − penalty`.
    pub net: f64,
    /// The share of ISPs the history covers.
    pub coverage: f64,
}

/// A value to 4 decimals: UFTP's CurrencyAmount, and the energies and shares heatflex reports.
pub fn four_decimals(v: f64) -> f64 {
    (v * 10_000.0).round() / 10_000.0
}

use four_decimals as money;

impl SettledIsp {
    /// The ISP in whole watts, as UFTP carries powers and heatflex reports them.
    pub fn in_whole_watts(self) -> Self {
        Self {
            baseline_w: self.baseline_w.round(),
            ordered_w: self.ordered_w.round(),
            actual_w: self.actual_w.map(f64::round),
            delivered_w: self.delivered_w.round(),
            deficiency_w: self.deficiency_w.round(),
            ..self
        }
    }
}

/// Settles an order's ISPs (each `isp_s` long) in congesting direction `c` under `contract`;
/// `order_price` is the order's price (the option's × the activation factor).
pub fn settle(
    isps: &[IspInput],
    isp_s: i64,
    c: f64,
    order_price: f64,
    contract: &Contract,
) -> Settlement {
    let kwh = |w: f64| w * isp_s as f64 / 3.6e6;
    let settled: Vec<SettledIsp> = isps
        .iter()
        .map(|i| {
            let (delivered, deficiency) = i.actual_w.map_or((0.0, 0.0), |a| {
                (
                    delivered_w(a, i.baseline_w, i.ordered_w),
                    deficiency_w(a, i.baseline_w, i.ordered_w, c),
                )
            });
            SettledIsp {
                start: i.start,
                baseline_w: i.baseline_w,
                ordered_w: i.ordered_w,
                actual_w: i.actual_w,
                delivered_w: delivered,
                deficiency_w: deficiency,
            }
        })
        .collect();
    let ordered_kwh: f64 = settled.iter().map(|i| kwh(i.ordered_w.abs())).sum();
    let delivered_kwh: f64 = settled.iter().map(|i| kwh(i.delivered_w.abs())).sum();
    let deficiency_kwh: f64 = settled.iter().map(|i| kwh(i.deficiency_w)).sum();
    let share = if ordered_kwh > 0.0 {
        delivered_kwh / ordered_kwh
    } else {
        1.0
    };
    let price = money(match contract.price_mode {
        PriceMode::LumpSum if share >= contract.delivery_threshold - 1e-9 => order_price,
        PriceMode::LumpSum => 0.0,
        PriceMode::PerDelivered => contract.fee_per_mwh * delivered_kwh / 1000.0,
    });
    let penalty = money(contract.penalty_per_mwh * deficiency_kwh / 1000.0);
    let covered = settled.iter().filter(|i| i.actual_w.is_some()).count();
    Settlement {
        coverage: if settled.is_empty() {
            1.0
        } else {
            covered as f64 / settled.len() as f64
        },
        isps: settled,
        ordered_kwh,
        delivered_kwh,
        delivered_energy_share: share,
        deficiency_kwh,
        price,
        penalty,
        net: money(price - penalty),
    }
}

/// An ISP's shortfall against the frozen baseline, explained with the ex-post baseline E (the
/// building's controller re-run over the day from the measured state on the observed weather):
/// W, in the ordered direction (positive: less of the ordered move than agreed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ExplainedIsp {
    pub start: i64,
    pub ex_post_baseline_w: f64,
    /// s·(B + F − A) with s the sign of F: how far the actual falls short of the frozen target.
    pub shortfall_w: f64,
    /// s·(B − E): the part the frozen baseline's own error explains (frozen minus ex-post, in
    /// the ordered direction).
    pub forecast_error_w: f64,
    /// s·(E + F − A): the part the house did not move from where it would have been.
    pub non_delivery_w: f64,
}

/// Splits an ISP's shortfall into forecast error and non-delivery (the two add up to it);
/// `None` where the history does not cover it.
pub fn explain(isp: &SettledIsp, ex_post_w: f64) -> Option<ExplainedIsp> {
    let actual = isp.actual_w?;
    let s = if isp.ordered_w < 0.0 { -1.0 } else { 1.0 };
    let (b, f, e) = (isp.baseline_w, isp.ordered_w, ex_post_w);
    Some(ExplainedIsp {
        start: isp.start,
        ex_post_baseline_w: e,
        shortfall_w: s * (b + f - actual),
        forecast_error_w: s * (b - e),
        non_delivery_w: s * (e + f - actual),
    })
}

/// What a DSO's FlexSettlement states for one ISP of an order (W).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatedIsp {
    pub start: i64,
    pub baseline_w: f64,
    pub ordered_w: f64,
    pub actual_w: f64,
    pub delivered_w: f64,
    pub deficiency_w: f64,
}

/// What a DSO's FlexSettlement states for an order: its ISPs (one per ISP) and the money.
#[derive(Debug, Clone, PartialEq)]
pub struct StatedOrder {
    pub isps: Vec<StatedIsp>,
    pub price: f64,
    pub penalty: f64,
    pub net: f64,
}

/// The most disagreements a dispute reason lists (the rest are counted).
const LISTED_DISPUTES: usize = 5;

/// Where a DSO's figures for an order disagree with heatflex's `ours`, each naming the ISP (or
/// the money field) and both values; empty when they agree. Powers agree within the larger of
/// the contract's share of the ISP's ordered power and its floor; the price and the penalty
/// within the same share of heatflex's (at least 0.01); the net must be the stated price less the
/// stated penalty.
pub fn disputes(ours: &Settlement, theirs: &StatedOrder, contract: &Contract) -> Vec<String> {
    let mut found = Vec::new();
    let mut seen = Vec::new();
    for t in &theirs.isps {
        let Some(o) = ours.isps.iter().find(|o| o.start == t.start) else {
            found.push(format!("ISP {} is not one of the order's", t.start));
            continue;
        };
        seen.push(t.start);
        let tolerance =
            (contract.tolerance_share * o.ordered_w.abs()).max(contract.tolerance_floor_w);
        let fields = [
            ("BaselinePower", Some(o.baseline_w), t.baseline_w),
            ("OrderedFlexPower", Some(o.ordered_w), t.ordered_w),
            ("ActualPower", o.actual_w, t.actual_w),
            ("DeliveredFlexPower", Some(o.delivered_w), t.delivered_w),
            ("PowerDeficiency", Some(o.deficiency_w), t.deficiency_w),
        ];
        for (name, ours_w, theirs_w) in fields {
            match ours_w {
                None => found.push(format!(
                    "ISP {} {name} {theirs_w:.0} W: heatflex has no meter data for it",
                    t.start
                )),
                Some(w) if (w - theirs_w).abs() > tolerance => found.push(format!(
                    "ISP {} {name} {theirs_w:.0} W, heatflex {w:.0} W",
                    t.start
                )),
                Some(_) => {}
            }
        }
    }
    for o in &ours.isps {
        if !seen.contains(&o.start) {
            found.push(format!("ISP {} of the order is missing", o.start));
        }
    }
    for (name, ours_money, theirs_money) in [
        ("Price", ours.price, theirs.price),
        ("Penalty", ours.penalty, theirs.penalty),
    ] {
        if (ours_money - theirs_money).abs()
            > (contract.tolerance_share * ours_money.abs()).max(0.01)
        {
            found.push(format!("{name} {theirs_money}, heatflex {ours_money}"));
        }
    }
    if (theirs.net - (theirs.price - theirs.penalty)).abs() > 1e-4 {
        found.push(format!(
            "NetSettlement {} is not Price − Penalty ({})",
            theirs.net,
            money(theirs.price - theirs.penalty)
        ));
    }
    found
}

/// The reason of a dispute: the first [`LISTED_DISPUTES`] disagreements and how many more.
pub fn dispute_reason(disputes: &[String]) -> Option<String> {
    if disputes.is_empty() {
        return None;
    }
    let mut reason = disputes[..disputes.len().min(LISTED_DISPUTES)].join("; ");
    if disputes.len() > LISTED_DISPUTES {
        reason.push_str(&format!("; and {} more", disputes.len() - LISTED_DISPUTES));
    }
    Some(reason)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// USEF's worked example (settle phase, "Settlement calculations"): baseline 10 MW, 2 MW
    /// ordered down, a fee of 7 €/MW and a penalty of 11 €/MW, single-sided. With rates per MWh,
    /// one ISP of an hour is the example's settlement interval.
    #[test]
    fn usefs_worked_example_settles_at_its_figures() {
        let contract = Contract {
            price_mode: PriceMode::PerDelivered,
            delivery_threshold: 0.0,
            fee_per_mwh: 7.0,
            penalty_per_mwh: 11.0,
            ..Contract::default()
        };
        let mw = 1e6;
        for (allocation, delivered, deficiency, net) in [
            (7.0, 2.0, 0.0, 14.0),
            (8.0, 2.0, 0.0, 14.0),
            (9.0, 1.0, 1.0, -4.0),
            (10.0, 0.0, 2.0, -22.0),
            (11.0, 0.0, 3.0, -33.0),
        ] {
            let isp = IspInput {
                start: 1,
                baseline_w: 10.0 * mw,
                ordered_w: -2.0 * mw,
                actual_w: Some(allocation * mw),
            };
            let s = settle(&[isp], 3600, 1.0, 0.0, &contract);
            assert_eq!(s.isps[0].delivered_w, -delivered * mw, "{allocation} MW");
            assert_eq!(s.isps[0].deficiency_w, deficiency * mw, "{allocation} MW");
            assert_eq!(s.net, net, "{allocation} MW");
        }
        assert_eq!(
            delivered_w(1500.0, 1000.0, 800.0),
            500.0,
            "over-delivery is capped"
        );
    }

    #[test]
    fn a_lump_sum_is_paid_from_the_threshold_on_and_missing_data_delivers_nothing() {
        let contract = Contract::default();
        let isp = |start, actual_w| IspInput {
            start,
            baseline_w: 2000.0,
            ordered_w: -1000.0,
            actual_w,
        };
        let full = settle(
            &[isp(1, Some(1000.0)), isp(2, Some(900.0))],
            900,
            1.0,
            50.0,
            &contract,
        );
        assert_eq!((full.delivered_energy_share, full.price), (1.0, 50.0));
        assert_eq!((full.deficiency_kwh, full.coverage), (0.0, 1.0));
        // Half delivered in one ISP, nothing known of the other: a quarter, under 80 %.
        let short = settle(
            &[isp(1, Some(1500.0)), isp(2, None)],
            900,
            1.0,
            50.0,
            &contract,
        );
        assert_eq!(short.delivered_energy_share, 0.25);
        assert_eq!((short.price, short.coverage), (0.0, 0.5));
        assert!((short.deficiency_kwh - 0.125).abs() < 1e-12, "{short:?}");
        // Too little consumption asked for: using less than B + F is the deficiency.
        let up = IspInput {
            start: 1,
            baseline_w: 1000.0,
            ordered_w: 1000.0,
            actual_w: Some(1200.0),
        };
        let s = settle(&[up], 900, -1.0, 10.0, &contract);
        assert_eq!(
            (s.isps[0].delivered_w, s.isps[0].deficiency_w),
            (200.0, 800.0)
        );
    }

    #[test]
    fn an_isps_power_comes_from_intervals_that_tile_it_else_from_a_sample_per_step() {
        use super::super::history::{MeterInterval, StoredInterval};
        use super::super::measurement::Measurement;
        let t0: chrono::DateTime<chrono::Utc> = "2024-01-15T16:00:00Z".parse().unwrap();
        let at = |min: i64| t0 + chrono::Duration::minutes(min);
        let interval = |min, kwh| StoredInterval {
            interval_s: 300,
            row: MeterInterval {
                start: at(min),
                electricity_kwh: kwh,
                indoor_c: None,
                outdoor_c: None,
                tank_c: None,
                supply_c: None,
                heat_kwh: None,
            },
        };
        let sample = |min, w| Measurement {
            id: String::new(),
            building_id: String::new(),
            measured_at: at(min),
            indoor_c: 21.0,
            tank_c: 45.0,
            power_w: Some(w),
            created_at: String::new(),
        };
        let intervals = [interval(0, 0.1), interval(5, 0.2), interval(10, 0.3)];
        let samples = [sample(5, 1000.0), sample(10, 2000.0), sample(15, 3000.0)];
        let (w, source) = isp_average_power(&intervals, &samples, t0, 900).unwrap();
        assert!((w - 2400.0).abs() < 1e-9, "0.6 kWh in 15 min: {w}");
        assert_eq!(source, ActualSource::Meter);
        assert_eq!(
            isp_average_power(&intervals[..2], &samples, t0, 900),
            Some((2000.0, ActualSource::Telemetry)),
            "intervals with a gap: the samples"
        );
        assert_eq!(
            isp_average_power(&intervals[..2], &samples[..2], t0, 900),
            None
        );
    }

    #[test]
    fn the_congesting_direction_follows_the_requested_isps() {
        let isp = |disposition, min_power, max_power| FlexRequestIsp {
            disposition,
            min_power,
            max_power,
            start: 1,
            duration: 1,
        };
        use Disposition::{Available, Requested};
        assert_eq!(congestion_direction(&[isp(Requested, -9000, -500)]), 1.0);
        assert_eq!(
            congestion_direction(&[isp(Available, -9000, 9000), isp(Requested, 500, 9000)]),
            -1.0
        );
        assert_eq!(congestion_direction(&[isp(Available, -9000, 9000)]), 1.0);
    }

    #[test]
    fn a_dsos_figures_agree_within_the_tolerance_and_a_dispute_names_the_isp_and_both_values() {
        let contract = Contract::default();
        let inputs: Vec<IspInput> = (69..73)
            .map(|start| IspInput {
                start,
                baseline_w: 3000.0,
                ordered_w: -2000.0,
                actual_w: Some(1200.0),
            })
            .collect();
        let ours = settle(&inputs, 900, 1.0, 40.0, &contract);
        let stated = |actual_w: f64| StatedOrder {
            isps: ours
                .isps
                .iter()
                .map(|i| StatedIsp {
                    start: i.start,
                    baseline_w: i.baseline_w,
                    ordered_w: i.ordered_w,
                    actual_w: if i.start == 70 { actual_w } else { 1200.0 },
                    delivered_w: i.delivered_w,
                    deficiency_w: i.deficiency_w,
                })
                .collect(),
            price: 40.0,
            penalty: 0.0,
            net: 40.0,
        };
        // 5 % of 2 kW is 100 W.
        assert!(disputes(&ours, &stated(1290.0), &contract).is_empty());
        let off = disputes(&ours, &stated(1200.0 * 1.3), &contract);
        assert_eq!(off, ["ISP 70 ActualPower 1560 W, heatflex 1200 W"]);
        let mut short = stated(1200.0);
        short.isps.pop();
        short.net = 39.0;
        let reason = dispute_reason(&disputes(&ours, &short, &contract)).unwrap();
        assert!(
            reason.contains("ISP 72 of the order is missing"),
            "{reason}"
        );
        assert!(reason.contains("NetSettlement 39"), "{reason}");
    }

    #[test]
    fn contracts_out_of_range_name_their_field() {
        let bad = Contract {
            delivery_threshold: 1.5,
            ..Contract::default()
        };
        assert_eq!(bad.checked().unwrap_err().field, "delivery_threshold");
        let bad = Contract {
            penalty_per_mwh: -1.0,
            ..Contract::default()
        };
        assert_eq!(bad.checked().unwrap_err().field, "penalty_per_mwh");
        assert!(Contract::default().checked().is_ok());
    }

    proptest! {
        /// Whatever the powers and the contract: delivered lies between 0 and the ordered, in its
        /// direction; the deficiency is never negative; the net is the price less the penalty.
        #[test]
        fn delivered_is_bounded_deficiency_not_negative_net_is_price_less_penalty(
            isps in proptest::collection::vec(
                (-20_000i64..20_000, -10_000i64..10_000, proptest::option::of(-20_000i64..20_000)),
                1..40,
            ),
            up in any::<bool>(),
            per_delivered in any::<bool>(),
            threshold in 0.0f64..1.0,
            fee in 0.0f64..5000.0,
            penalty in 0.0f64..5000.0,
            price in 0.0f64..1000.0,
        ) {
            let inputs: Vec<IspInput> = isps
                .iter()
                .enumerate()
                .map(|(k, (b, f, a))| IspInput {
                    start: k as i64 + 1,
                    baseline_w: *b as f64,
                    ordered_w: *f as f64,
                    actual_w: a.map(|a| a as f64),
                })
                .collect();
            let contract = Contract {
                price_mode: if per_delivered { PriceMode::PerDelivered } else { PriceMode::LumpSum },
                delivery_threshold: threshold,
                fee_per_mwh: fee,
                penalty_per_mwh: penalty,
                ..Contract::default()
            };
            let s = settle(&inputs, 900, if up { -1.0 } else { 1.0 }, price, &contract);
            for i in &s.isps {
                prop_assert!(i.delivered_w.abs() <= i.ordered_w.abs() + 1e-9);
                prop_assert!(i.delivered_w * i.ordered_w >= 0.0);
                prop_assert!(i.deficiency_w >= 0.0);
            }
            prop_assert!(s.delivered_kwh <= s.ordered_kwh + 1e-9);
            prop_assert!((0.0..=1.0 + 1e-12).contains(&s.delivered_energy_share));
            prop_assert!(s.deficiency_kwh >= 0.0 && s.penalty >= 0.0 && s.price >= 0.0);
            prop_assert!((s.net - (s.price - s.penalty)).abs() < 1e-9);
        }

        /// Forecast error and non-delivery add up to the shortfall against the frozen baseline;
        /// an ex-post baseline equal to the frozen one leaves all of it to non-delivery.
        #[test]
        fn forecast_error_and_non_delivery_add_up_to_the_shortfall(
            b in -20_000i64..20_000,
            f in -10_000i64..10_000,
            a in -20_000i64..20_000,
            e in -20_000i64..20_000,
        ) {
            let isp = SettledIsp {
                start: 1,
                baseline_w: b as f64,
                ordered_w: f as f64,
                actual_w: Some(a as f64),
                delivered_w: 0.0,
                deficiency_w: 0.0,
            };
            let x = explain(&isp, e as f64).unwrap();
            prop_assert!((x.forecast_error_w + x.non_delivery_w - x.shortfall_w).abs() < 1e-9);
            let same = explain(&isp, b as f64).unwrap();
            prop_assert_eq!(same.forecast_error_w, 0.0);
            prop_assert_eq!(same.non_delivery_w, same.shortfall_w);
            let uncovered = SettledIsp { actual_w: None, ..isp };
            prop_assert!(explain(&uncovered, e as f64).is_none());
        }
    }

    #[test]
    fn a_reduction_met_against_a_baseline_that_was_too_high_is_partly_forecast_error() {
        // Ordered 1 kW down from a frozen 3 kW; on the milder day it had, the house would have
        // used 2.5 kW, and it used 2.2 kW. Against the frozen target of 2 kW it is 0.2 kW short;
        // the frozen baseline was 0.5 kW too high, which flatters the delivery (−0.5 kW), and
        // the house moved only 0.3 kW of the ordered 1 kW from where it would have been: 0.7 kW
        // not delivered.
        let isp = SettledIsp {
            start: 1,
            baseline_w: 3000.0,
            ordered_w: -1000.0,
            actual_w: Some(2200.0),
            delivered_w: 800.0,
            deficiency_w: 200.0,
        };
        let x = explain(&isp, 2500.0).unwrap();
        assert_eq!(
            (x.shortfall_w, x.forecast_error_w, x.non_delivery_w),
            (200.0, -500.0, 700.0)
        );
    }
}
