//! A building's history: the meter's intervals (heat-pump electricity, and what else the house
//! measured over the same interval), checked as a whole upload before anything is kept, and
//! their aggregation to coarser resolutions. The instants (indoor, tank and power at a moment)
//! are [`super::measurement::Measurement`]s, the other kind of row of the same history.
//!
//! An upload is uniform: one interval length, 1–60 min, every start on that length's grid (whole
//! multiples of it since 1970-01-01T00:00Z) and in order. Missing intervals are gaps, not
//! errors: a step between two starts may be any whole number of intervals.

use std::collections::BTreeMap;

use chrono::{DateTime, TimeZone, Utc};

use super::measurement::{INDOOR_RANGE_C, POWER_RANGE_W, TANK_RANGE_C};

/// Rows one upload may carry.
pub const MAX_ROWS: usize = 100_000;
/// The interval lengths a meter upload may have (s).
pub const INTERVAL_RANGE_S: (i64, i64) = (60, 3600);
/// Outdoor air (°C): beyond the Swedish records on either side.
pub const OUTDOOR_RANGE_C: (f64, f64) = (-55.0, 45.0);
/// Supply water (°C): the same range as the tank's.
pub const SUPPLY_RANGE_C: (f64, f64) = TANK_RANGE_C;
/// The most heat a heat meter can count per hour of interval (kWh/h): five times the largest
/// electric power accepted, a COP of 5 at full power.
pub const MAX_HEAT_KW: f64 = 5.0 * POWER_RANGE_W.1 / 1000.0;
/// How far past the receiving clock an interval may end (clock skew between meter and heatflex).
pub const MAX_CLOCK_SKEW_S: i64 = super::measurement::MAX_CLOCK_SKEW_S;

/// The columns of a meter row, as the CSV header and the JSON fields name them.
pub const COLUMNS: [&str; 7] = [
    "time",
    "electricity_kwh",
    "indoor_c",
    "outdoor_c",
    "tank_c",
    "supply_c",
    "heat_kwh",
];

/// An interval as ISO 8601 writes it (`PT15M`, `PT1H`): whole minutes, 1–60 min; seconds.
pub fn parse_interval(text: &str) -> Option<i64> {
    if text == "PT1H" {
        return Some(3600);
    }
    let minutes: i64 = text.strip_prefix("PT")?.strip_suffix('M')?.parse().ok()?;
    let s = minutes * 60;
    (INTERVAL_RANGE_S.0..=INTERVAL_RANGE_S.1)
        .contains(&s)
        .then_some(s)
}

/// One row as received, every cell still text or a number to be checked (`None`: blank).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RawRow {
    pub time: Option<String>,
    pub cells: [Option<Cell>; 6],
}

/// A cell of a numeric column: a JSON number, or CSV text still to be read.
#[derive(Debug, Clone, PartialEq)]
pub enum Cell {
    Number(f64),
    Text(String),
}

/// One meter interval: what the heat pump used from `start` for the upload's interval, and the
/// means (temperatures) or sums (heat) the house measured over it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeterInterval {
    pub start: DateTime<Utc>,
    pub electricity_kwh: f64,
    pub indoor_c: Option<f64>,
    pub outdoor_c: Option<f64>,
    pub tank_c: Option<f64>,
    pub supply_c: Option<f64>,
    pub heat_kwh: Option<f64>,
}

/// A stored interval: a meter interval with its length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StoredInterval {
    pub interval_s: i64,
    pub row: MeterInterval,
}

/// A checked upload: uniform intervals, in order, each within its ranges.
#[derive(Debug, Clone, PartialEq)]
pub struct MeterBatch {
    interval_s: i64,
    rows: Vec<MeterInterval>,
}

/// What is wrong with an upload: the row (0-based, in the order sent) and column at fault (empty:
/// the whole row), or the upload as a whole (`row: None`).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{detail}")]
pub struct HistoryError {
    pub row: Option<usize>,
    pub column: &'static str,
    pub detail: String,
}

impl HistoryError {
    fn at(row: usize, column: &'static str, detail: impl Into<String>) -> Self {
        Self {
            row: Some(row),
            column,
            detail: format!("row {}, `{column}`: {}", row + 1, detail.into()),
        }
    }

    fn whole(column: &'static str, detail: impl Into<String>) -> Self {
        Self {
            row: None,
            column,
            detail: detail.into(),
        }
    }

    /// The request field at fault: `rows[i].column`, `rows[i]` (the whole row), or the column
    /// alone.
    pub fn field(&self) -> String {
        match (self.row, self.column) {
            (Some(i), "") => format!("rows[{i}]"),
            (Some(i), column) => format!("rows[{i}].{column}"),
            (None, column) => column.to_owned(),
        }
    }
}

/// The ranges of the numeric columns and their units (`electricity_kwh` and `heat_kwh` scale
/// with the interval).
fn range_of(column: &str, interval_h: f64) -> ((f64, f64), &'static str) {
    match column {
        "electricity_kwh" => ((0.0, POWER_RANGE_W.1 / 1000.0 * interval_h), "kWh"),
        "heat_kwh" => ((0.0, MAX_HEAT_KW * interval_h), "kWh"),
        "indoor_c" => (INDOOR_RANGE_C, "°C"),
        "outdoor_c" => (OUTDOOR_RANGE_C, "°C"),
        "tank_c" => (TANK_RANGE_C, "°C"),
        "supply_c" => (SUPPLY_RANGE_C, "°C"),
        _ => unreachable!("a numeric column"),
    }
}

fn number(row: usize, column: &'static str, cell: &Cell) -> Result<f64, HistoryError> {
    let v = match cell {
        Cell::Number(v) => *v,
        Cell::Text(text) => text.trim().parse::<f64>().map_err(|_| {
            HistoryError::at(
                row,
                column,
                format!("`{}` is not a number", text.escape_debug()),
            )
        })?,
    };
    if v.is_finite() {
        Ok(v)
    } else {
        Err(HistoryError::at(row, column, "is not a finite number"))
    }
}

fn parse_time(row: usize, text: &str) -> Result<DateTime<Utc>, HistoryError> {
    DateTime::parse_from_rfc3339(text.trim())
        .map(|t| t.with_timezone(&Utc))
        .map_err(|e| {
            HistoryError::at(
                row,
                "time",
                format!(
                    "`{}` is not an RFC 3339 time with an offset ({e})",
                    text.escape_debug()
                ),
            )
        })
}

/// The interval an upload's starts imply: the most common step between two of them (the smaller
/// of equally common ones); the others are that step with gaps, or mixed intervals.
fn inferred_interval(starts: &[DateTime<Utc>]) -> Option<i64> {
    let mut counts = BTreeMap::<i64, usize>::new();
    for w in starts.windows(2) {
        *counts.entry((w[1] - w[0]).num_seconds()).or_default() += 1;
    }
    let most = counts.values().copied().max()?;
    counts.into_iter().find(|(_, n)| *n == most).map(|(s, _)| s)
}

impl MeterBatch {
    /// Checks an upload received at `now`. `interval_s` is the interval the sender declares; without
    /// it the most common step between two rows is the interval (one row then needs it declared).
    pub fn parse(
        raw: Vec<RawRow>,
        interval_s: Option<i64>,
        now: DateTime<Utc>,
    ) -> Result<Self, HistoryError> {
        if raw.is_empty() {
            return Err(HistoryError::whole("rows", "the upload has no rows"));
        }
        if raw.len() > MAX_ROWS {
            return Err(HistoryError::whole(
                "rows",
                format!(
                    "{} rows; an upload carries at most {MAX_ROWS} (send the rest in another)",
                    raw.len()
                ),
            ));
        }
        let mut starts = Vec::with_capacity(raw.len());
        for (i, r) in raw.iter().enumerate() {
            let time = r
                .time
                .as_deref()
                .ok_or_else(|| HistoryError::at(i, "time", "is required"))?;
            let start = parse_time(i, time)?;
            if let Some(&previous) = starts.last()
                && start <= previous
            {
                return Err(HistoryError::at(
                    i,
                    "time",
                    format!(
                        "{} is not after the row before ({}): rows must be in order, each once",
                        start.to_rfc3339(),
                        previous.to_rfc3339()
                    ),
                ));
            }
            starts.push(start);
        }
        let interval_s = match interval_s.or_else(|| inferred_interval(&starts)) {
            Some(s) => s,
            None => {
                return Err(HistoryError::whole(
                    "interval",
                    "one row does not show its interval: give `interval` (e.g. PT15M)",
                ));
            }
        };
        if !(INTERVAL_RANGE_S.0..=INTERVAL_RANGE_S.1).contains(&interval_s) || interval_s % 60 != 0
        {
            return Err(HistoryError::whole(
                "interval",
                format!(
                    "intervals of {interval_s} s; a meter upload has whole minutes, 1 to 60 min"
                ),
            ));
        }
        // On the grid, every step is a whole number of intervals: a gap, or mixed intervals
        // where it is not.
        for (i, start) in starts.iter().enumerate() {
            if start.timestamp() % interval_s != 0 {
                return Err(HistoryError::at(
                    i,
                    "time",
                    format!(
                        "{} is not on the {}-min grid (intervals start at whole multiples of it; \
                         mixed intervals?)",
                        start.to_rfc3339(),
                        interval_s / 60
                    ),
                ));
            }
        }
        let last_end = *starts.last().expect("rows") + chrono::Duration::seconds(interval_s);
        if (last_end - now).num_seconds() > MAX_CLOCK_SKEW_S {
            let i = raw.len() - 1;
            return Err(HistoryError::at(
                i,
                "time",
                format!(
                    "the interval ends at {}, in the future",
                    last_end.to_rfc3339()
                ),
            ));
        }
        let interval_h = interval_s as f64 / 3600.0;
        let mut rows = Vec::with_capacity(raw.len());
        for (i, (r, start)) in raw.into_iter().zip(starts).enumerate() {
            let mut values = [None; 6];
            for (k, cell) in r.cells.iter().enumerate() {
                let column = COLUMNS[k + 1];
                let Some(cell) = cell else { continue };
                if matches!(cell, Cell::Text(t) if t.trim().is_empty()) {
                    continue;
                }
                let v = number(i, column, cell)?;
                let ((lo, hi), unit) = range_of(column, interval_h);
                if !(lo..=hi).contains(&v) {
                    return Err(HistoryError::at(
                        i,
                        column,
                        format!("{v} {unit} is outside {lo}..{hi} {unit}"),
                    ));
                }
                values[k] = Some(v);
            }
            let electricity_kwh =
                values[0].ok_or_else(|| HistoryError::at(i, "electricity_kwh", "is required"))?;
            rows.push(MeterInterval {
                start,
                electricity_kwh,
                indoor_c: values[1],
                outdoor_c: values[2],
                tank_c: values[3],
                supply_c: values[4],
                heat_kwh: values[5],
            });
        }
        Ok(Self { interval_s, rows })
    }

    pub fn interval_s(&self) -> i64 {
        self.interval_s
    }

    pub fn rows(&self) -> &[MeterInterval] {
        &self.rows
    }

    /// The first start and the last interval's end.
    pub fn span(&self) -> (DateTime<Utc>, DateTime<Utc>) {
        let last = self.rows.last().expect("a batch has rows").start;
        (
            self.rows[0].start,
            last + chrono::Duration::seconds(self.interval_s),
        )
    }
}

/// Reads a CSV upload: a header naming `time`, `electricity_kwh` and any of the optional columns
/// (in any order; other columns are refused), then one row per interval.
pub fn read_csv(bytes: &[u8]) -> Result<Vec<RawRow>, HistoryError> {
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .flexible(false)
        .from_reader(bytes);
    let header = reader
        .headers()
        .map_err(|e| HistoryError::whole("header", format!("the CSV header: {e}")))?
        .clone();
    let mut places = Vec::with_capacity(header.len());
    for name in header.iter() {
        let Some(k) = COLUMNS.iter().position(|c| *c == name) else {
            return Err(HistoryError::whole(
                "header",
                format!(
                    "unknown column `{}`; the columns are {}",
                    name.escape_debug(),
                    COLUMNS.join(", ")
                ),
            ));
        };
        if places.contains(&k) {
            return Err(HistoryError::whole(
                "header",
                format!("column `{name}` appears twice"),
            ));
        }
        places.push(k);
    }
    for required in ["time", "electricity_kwh"] {
        if !header.iter().any(|h| h == required) {
            return Err(HistoryError::whole(
                "header",
                format!("the CSV has no `{required}` column"),
            ));
        }
    }
    let mut rows = Vec::new();
    for (i, record) in reader.records().enumerate() {
        let record = record.map_err(|e| HistoryError {
            row: Some(i),
            column: "",
            detail: format!("row {}: unreadable CSV row ({e})", i + 1),
        })?;
        if rows.len() == MAX_ROWS {
            return Err(HistoryError::whole(
                "rows",
                format!("more than {MAX_ROWS} rows; send the rest in another upload"),
            ));
        }
        let mut row = RawRow::default();
        for (cell, &k) in record.iter().zip(&places) {
            if k == 0 {
                row.time = (!cell.is_empty()).then(|| cell.to_owned());
            } else {
                row.cells[k - 1] = (!cell.is_empty()).then(|| Cell::Text(cell.to_owned()));
            }
        }
        rows.push(row);
    }
    Ok(rows)
}

/// An interval read back: as stored, or a bucket of stored intervals with the sums of energy,
/// the means of temperatures weighted by the intervals that have them, and the share of the bucket
/// that stored intervals cover. A bucket's `heat_kwh` is there only when every stored interval in
/// it has a heat reading (a sum over part of the bucket would read as too little heat).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aggregate {
    /// Its start and values.
    pub values: MeterInterval,
    pub duration_s: i64,
    pub coverage: f64,
}

/// The resolutions history is read at, besides as stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resolution {
    QuarterHour,
    Hour,
    /// A local day of the building's time zone (23 or 25 h at the clock changes).
    Day,
}

impl Resolution {
    pub fn parse(text: &str) -> Option<Self> {
        match text {
            "PT15M" => Some(Self::QuarterHour),
            "PT1H" => Some(Self::Hour),
            "P1D" => Some(Self::Day),
            _ => None,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Self::QuarterHour => "PT15M",
            Self::Hour => "PT1H",
            Self::Day => "P1D",
        }
    }

    /// The length of its buckets, when fixed (s); a local day's varies.
    fn fixed_s(self) -> Option<i64> {
        match self {
            Self::QuarterHour => Some(900),
            Self::Hour => Some(3600),
            Self::Day => None,
        }
    }

    /// The bucket `t` falls in: its start and end.
    fn bucket(self, t: DateTime<Utc>, tz: chrono_tz::Tz) -> (DateTime<Utc>, DateTime<Utc>) {
        match self.fixed_s() {
            Some(s) => {
                let start = t.timestamp().div_euclid(s) * s;
                let at = |x| Utc.timestamp_opt(x, 0).single().expect("in range");
                (at(start), at(start + s))
            }
            None => {
                let day = t.with_timezone(&tz).date_naive();
                // The day's first instant: midnight, or the hour after it where a clock
                // change skips midnight (a few zones do).
                let midnight = |d: chrono::NaiveDate| {
                    let at = |h| tz.from_local_datetime(&d.and_hms_opt(h, 0, 0)?).earliest();
                    at(0)
                        .or_else(|| at(1))
                        .expect("a day has a first hour")
                        .with_timezone(&Utc)
                };
                (midnight(day), midnight(day.succ_opt().expect("in range")))
            }
        }
    }
}

/// The stored intervals as they are (`resolution: None`), or their weighted means and sums per
/// bucket of `resolution`, in order. A stored interval longer than the bucket (hourly rows read at
/// PT15M) cannot be split: refused, naming `resolution`.
pub fn aggregate(
    stored: &[StoredInterval],
    resolution: Option<Resolution>,
    tz: chrono_tz::Tz,
) -> Result<Vec<Aggregate>, HistoryError> {
    let Some(resolution) = resolution else {
        return Ok(stored
            .iter()
            .map(|s| Aggregate {
                values: s.row,
                duration_s: s.interval_s,
                coverage: 1.0,
            })
            .collect());
    };
    if let Some(bucket_s) = resolution.fixed_s()
        && let Some(long) = stored.iter().find(|s| s.interval_s > bucket_s)
    {
        return Err(HistoryError::whole(
            "resolution",
            format!(
                "intervals of {} min are stored from {} on: they cannot be split into {}",
                long.interval_s / 60,
                long.row.start.to_rfc3339(),
                resolution.as_str()
            ),
        ));
    }
    #[derive(Default)]
    struct Acc {
        end: Option<DateTime<Utc>>,
        covered_s: i64,
        electricity: f64,
        means: [(f64, f64); 4],
        heat: f64,
        heat_complete: bool,
    }
    let mut buckets: BTreeMap<DateTime<Utc>, Acc> = BTreeMap::new();
    for s in stored {
        let (start, end) = resolution.bucket(s.row.start, tz);
        let acc = buckets.entry(start).or_insert_with(|| Acc {
            heat_complete: true,
            ..Acc::default()
        });
        acc.end = Some(end);
        acc.covered_s += s.interval_s;
        acc.electricity += s.row.electricity_kwh;
        let weight = s.interval_s as f64;
        for (k, v) in [
            s.row.indoor_c,
            s.row.outdoor_c,
            s.row.tank_c,
            s.row.supply_c,
        ]
        .into_iter()
        .enumerate()
        {
            if let Some(v) = v {
                acc.means[k].0 += v * weight;
                acc.means[k].1 += weight;
            }
        }
        match s.row.heat_kwh {
            Some(h) => acc.heat += h,
            None => acc.heat_complete = false,
        }
    }
    Ok(buckets
        .into_iter()
        .map(|(start, acc)| {
            let duration_s = (acc.end.expect("set") - start).num_seconds();
            let mean = |k: usize| {
                let (sum, weight) = acc.means[k];
                (weight > 0.0).then(|| sum / weight)
            };
            Aggregate {
                values: MeterInterval {
                    start,
                    electricity_kwh: acc.electricity,
                    indoor_c: mean(0),
                    outdoor_c: mean(1),
                    tank_c: mean(2),
                    supply_c: mean(3),
                    // Every bucket holds a stored interval.
                    heat_kwh: acc.heat_complete.then_some(acc.heat),
                },
                duration_s,
                coverage: acc.covered_s as f64 / duration_s as f64,
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(time: &str, kwh: &str) -> RawRow {
        RawRow {
            time: Some(time.into()),
            cells: [Some(Cell::Text(kwh.into())), None, None, None, None, None],
        }
    }

    fn now() -> DateTime<Utc> {
        "2026-01-01T00:00:00Z".parse().unwrap()
    }

    #[test]
    fn a_uniform_upload_with_a_gap_is_read_and_its_interval_inferred() {
        let batch = MeterBatch::parse(
            vec![
                row("2025-12-01T00:00:00+01:00", "0.30"),
                row("2025-12-01T00:15:00+01:00", "0.25"),
                row("2025-12-01T01:00:00+01:00", "0.40"),
            ],
            None,
            now(),
        )
        .unwrap();
        assert_eq!(batch.interval_s(), 900);
        assert_eq!(batch.rows().len(), 3);
        assert_eq!(batch.rows()[2].electricity_kwh, 0.40);
    }

    #[test]
    fn bad_rows_name_their_row_and_column() {
        let err = |rows: Vec<RawRow>| MeterBatch::parse(rows, None, now()).unwrap_err();
        let e = err(vec![
            row("2025-12-01T00:00:00Z", "0.3"),
            row("2025-12-01T00:15:00Z", "lots"),
        ]);
        assert_eq!(
            (e.field(), e.row),
            ("rows[1].electricity_kwh".into(), Some(1))
        );
        let e = err(vec![
            row("2025-12-01T00:15:00Z", "0.3"),
            row("2025-12-01T00:00:00Z", "0.3"),
        ]);
        assert_eq!(e.field(), "rows[1].time");
        assert!(e.detail.contains("in order"), "{}", e.detail);
        let e = err(vec![
            row("2025-12-01T00:00:00Z", "0.3"),
            row("2025-12-01T00:15:00Z", "0.3"),
            row("2025-12-01T00:40:00Z", "0.3"),
        ]);
        assert_eq!(e.field(), "rows[2].time");
        let e = err(vec![row("2025-12-01T00:00:00", "0.3"), row("x", "1")]);
        assert_eq!(e.field(), "rows[0].time");
        let e = err(vec![
            row("2025-12-01T00:00:00Z", "0.3"),
            row("2025-12-01T00:15:00Z", "9"),
        ]);
        assert_eq!(e.field(), "rows[1].electricity_kwh");
        assert!(e.detail.contains("outside 0..7.5 kWh"), "{}", e.detail);
        let mut blank = row("2025-12-01T00:15:00Z", "");
        blank.cells[1] = Some(Cell::Number(21.0));
        let e = err(vec![row("2025-12-01T00:00:00Z", "0.3"), blank]);
        assert_eq!(e.field(), "rows[1].electricity_kwh");
        let e = err(vec![
            row("2025-12-31T23:45:00Z", "0.3"),
            row("2026-01-01T00:00:00Z", "0.3"),
        ]);
        assert!(e.detail.contains("future"), "{}", e.detail);
        assert_eq!(
            MeterBatch::parse(vec![row("2025-12-01T00:00:00Z", "0.3")], None, now())
                .unwrap_err()
                .field(),
            "interval"
        );
    }

    #[test]
    fn csv_columns_come_in_any_order_and_blanks_are_allowed() {
        let csv = "indoor_c,time,electricity_kwh\n21.0,2025-12-01T00:00:00Z,0.3\n,2025-12-01T00:15:00Z,0.2\n";
        let batch = MeterBatch::parse(read_csv(csv.as_bytes()).unwrap(), None, now()).unwrap();
        assert_eq!(batch.rows()[0].indoor_c, Some(21.0));
        assert_eq!(batch.rows()[1].indoor_c, None);
        assert_eq!(read_csv(b"time,kwh\n").unwrap_err().column, "header");
        assert!(
            read_csv(b"time,indoor_c\n")
                .unwrap_err()
                .detail
                .contains("electricity_kwh")
        );
    }

    #[test]
    fn aggregates_sum_energy_weight_temperatures_and_show_coverage() {
        let at = |m: i64| {
            "2025-12-01T00:00:00Z".parse::<DateTime<Utc>>().unwrap() + chrono::Duration::minutes(m)
        };
        let stored: Vec<StoredInterval> = [
            (0, 1.0, Some(20.0), Some(3.0)),
            (15, 2.0, Some(22.0), None),
            (30, 1.0, None, Some(1.0)),
        ]
        .into_iter()
        .map(|(m, e, indoor, heat)| StoredInterval {
            interval_s: 900,
            row: MeterInterval {
                start: at(m),
                electricity_kwh: e,
                indoor_c: indoor,
                outdoor_c: None,
                tank_c: None,
                supply_c: None,
                heat_kwh: heat,
            },
        })
        .collect();
        let tz = chrono_tz::Europe::Stockholm;
        let hours = aggregate(&stored, Some(Resolution::Hour), tz).unwrap();
        assert_eq!(hours.len(), 1);
        assert_eq!(hours[0].values.electricity_kwh, 4.0);
        assert_eq!(hours[0].coverage, 0.75);
        assert_eq!(hours[0].values.indoor_c, Some(21.0));
        assert_eq!(hours[0].values.heat_kwh, None);
        // A local day: 2025-12-01 in Stockholm starts at 23:00 UTC the day before.
        let days = aggregate(&stored, Some(Resolution::Day), tz).unwrap();
        assert_eq!(
            days[0].values.start,
            "2025-11-30T23:00:00Z".parse::<DateTime<Utc>>().unwrap()
        );
        assert_eq!(days[0].duration_s, 86_400);
    }
}
