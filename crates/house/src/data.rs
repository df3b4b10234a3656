//! Loaders for the shipped data files. Each one checks what it reads (header, row count, units,
//! continuity of the time stamps, time zones, missing-value codes) and fails with the file, the
//! line and the problem.

use std::path::Path;

use chrono::{DateTime, Duration, FixedOffset, Utc};
use chrono_tz::Europe::Stockholm;

use crate::calendar;

/// A problem found in a data file: which file, which line (1-based; 0 = the file as a whole).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}:{line}: {problem}")]
pub struct DataError {
    pub file: String,
    pub line: usize,
    pub problem: String,
}

impl DataError {
    fn new(file: &str, line: usize, problem: impl Into<String>) -> Self {
        Self {
            file: file.to_owned(),
            line,
            problem: problem.into(),
        }
    }
}

fn read(path: &Path) -> Result<String, DataError> {
    std::fs::read_to_string(path)
        .map_err(|e| DataError::new(&path.display().to_string(), 0, format!("cannot read: {e}")))
}

/// Site of the weather station, from the EPW `LOCATION` line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Location {
    pub latitude_deg: f64,
    pub longitude_deg: f64,
    /// Offset of the file's local standard time from UTC, in hours.
    pub utc_offset_h: f64,
}

/// One hour of an EPW file. Temperatures are the values at the end of the hour; irradiances are
/// the averages over the hour (EPW convention: the energy received during the hour ending at the
/// row's hour, in Wh/m², equal numerically to the mean W/m²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpwHour {
    pub dry_bulb_c: f64,
    pub ghi_w_m2: f64,
    pub dni_w_m2: f64,
    pub dhi_w_m2: f64,
}

/// A typical weather year: 8760 hours from 1 January 01:00 to 31 December 24:00 local standard time.
#[derive(Debug, Clone, PartialEq)]
pub struct EpwYear {
    pub location: Location,
    pub hours: Vec<EpwHour>,
}

const EPW_HEADER_LINES: usize = 8;
const EPW_HOURS: usize = 8760;
const DAYS_IN_MONTH: [u32; 12] = [31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31];

/// Reads an EnergyPlus weather file (EPW) of a 365-day typical year with hourly rows.
pub fn load_epw(path: &Path) -> Result<EpwYear, DataError> {
    parse_epw(&read(path)?, &path.display().to_string())
}

/// Parses EPW text; `file` names the source in error messages.
pub fn parse_epw(text: &str, file: &str) -> Result<EpwYear, DataError> {
    let mut lines = text.lines();
    let first = lines
        .next()
        .ok_or_else(|| DataError::new(file, 1, "empty file: expected an EPW LOCATION line"))?;
    let loc: Vec<&str> = first.split(',').collect();
    if loc.first().map(|s| s.trim()) != Some("LOCATION") || loc.len() < 10 {
        return Err(DataError::new(
            file,
            1,
            "wrong header: an EPW file starts with a LOCATION line of 10 fields",
        ));
    }
    let num = |i: usize, what: &str| -> Result<f64, DataError> {
        loc[i].trim().parse::<f64>().map_err(|_| {
            DataError::new(
                file,
                1,
                format!("LOCATION {what} `{}` is not a number", loc[i]),
            )
        })
    };
    let location = Location {
        latitude_deg: num(6, "latitude")?,
        longitude_deg: num(7, "longitude")?,
        utc_offset_h: num(8, "time zone")?,
    };
    if !(-90.0..=90.0).contains(&location.latitude_deg)
        || !(-180.0..=180.0).contains(&location.longitude_deg)
        || !(-12.0..=14.0).contains(&location.utc_offset_h)
    {
        return Err(DataError::new(
            file,
            1,
            "LOCATION latitude, longitude or time zone out of range",
        ));
    }
    for n in 2..=EPW_HEADER_LINES {
        let line = lines
            .next()
            .ok_or_else(|| DataError::new(file, n, "truncated file: header ends before 8 lines"))?;
        if n == EPW_HEADER_LINES && !line.starts_with("DATA PERIODS") {
            return Err(DataError::new(
                file,
                n,
                "wrong header: line 8 must be DATA PERIODS",
            ));
        }
    }

    let mut hours = Vec::with_capacity(EPW_HOURS);
    let (mut month, mut day, mut hour) = (1u32, 1u32, 1u32);
    for (i, line) in lines.enumerate() {
        let line_no = EPW_HEADER_LINES + 1 + i;
        if line.trim().is_empty() {
            continue;
        }
        if hours.len() == EPW_HOURS {
            return Err(DataError::new(
                file,
                line_no,
                format!("more than {EPW_HOURS} hourly rows"),
            ));
        }
        let f: Vec<&str> = line.split(',').collect();
        if f.len() < 16 {
            return Err(DataError::new(
                file,
                line_no,
                format!("{} fields, an EPW data row has at least 16", f.len()),
            ));
        }
        let int = |i: usize, what: &str| -> Result<u32, DataError> {
            f[i].trim().parse::<u32>().map_err(|_| {
                DataError::new(
                    file,
                    line_no,
                    format!("{what} `{}` is not an integer", f[i]),
                )
            })
        };
        let (m, d, h) = (int(1, "month")?, int(2, "day")?, int(3, "hour")?);
        if (m, d, h) != (month, day, hour) {
            return Err(DataError::new(
                file,
                line_no,
                format!(
                    "gap or disorder: expected {month:02}-{day:02} hour {hour}, found {m:02}-{d:02} hour {h}"
                ),
            ));
        }
        let val = |i: usize, what: &str, missing: f64, lo: f64, hi: f64| {
            let v = f[i].trim().parse::<f64>().map_err(|_| {
                DataError::new(file, line_no, format!("{what} `{}` is not a number", f[i]))
            })?;
            if v >= missing {
                return Err(DataError::new(
                    file,
                    line_no,
                    format!("{what} is the missing-value code {}", f[i].trim()),
                ));
            }
            if !(lo..=hi).contains(&v) {
                return Err(DataError::new(
                    file,
                    line_no,
                    format!("{what} {v} outside the plausible range {lo}..{hi}"),
                ));
            }
            Ok(v)
        };
        hours.push(EpwHour {
            dry_bulb_c: val(6, "dry-bulb temperature (degC)", 99.9, -70.0, 70.0)?,
            ghi_w_m2: val(
                13,
                "global horizontal irradiance (Wh/m2)",
                9999.0,
                0.0,
                1500.0,
            )?,
            dni_w_m2: val(14, "direct normal irradiance (Wh/m2)", 9999.0, 0.0, 1500.0)?,
            dhi_w_m2: val(
                15,
                "diffuse horizontal irradiance (Wh/m2)",
                9999.0,
                0.0,
                1000.0,
            )?,
        });
        hour += 1;
        if hour > 24 {
            hour = 1;
            day += 1;
            if day > DAYS_IN_MONTH[(month - 1) as usize] {
                day = 1;
                month += 1;
            }
        }
    }
    if hours.len() != EPW_HOURS {
        return Err(DataError::new(
            file,
            EPW_HEADER_LINES + hours.len() + 1,
            format!(
                "truncated file: {} hourly rows, a typical year has {EPW_HOURS}",
                hours.len()
            ),
        ));
    }
    Ok(EpwYear { location, hours })
}

/// One hour of the SE3 day-ahead price.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PriceHour {
    pub eur_per_mwh: f64,
    pub sek_per_kwh: f64,
}

const PRICE_HEADER: &str = "timestamp_utc,timestamp_local_europe_stockholm,price_EUR_per_MWh,eur_sek_rate_SEK_per_EUR,price_SEK_per_kWh";

fn parse_utc(s: &str, file: &str, line: usize) -> Result<DateTime<Utc>, DataError> {
    if !s.ends_with('Z') {
        return Err(DataError::new(
            file,
            line,
            format!("time stamp `{s}` is not in UTC (must end in Z)"),
        ));
    }
    DateTime::parse_from_rfc3339(s)
        .map(|t| t.with_timezone(&Utc))
        .map_err(|e| DataError::new(file, line, format!("time stamp `{s}`: {e}")))
}

fn check_header(text: &str, expected: &str, file: &str) -> Result<(), DataError> {
    let header = text.lines().next().unwrap_or("").trim_end_matches('\r');
    if header != expected {
        return Err(DataError::new(
            file,
            1,
            format!("wrong header `{header}`, expected `{expected}`"),
        ));
    }
    Ok(())
}

/// Reads the hourly SE3 price series: one row per simulation-calendar hour, starting at the
/// calendar's epoch, without gaps.
pub fn load_prices(path: &Path) -> Result<Vec<PriceHour>, DataError> {
    parse_prices(&read(path)?, &path.display().to_string())
}

/// Parses the price CSV; `file` names the source in error messages.
pub fn parse_prices(text: &str, file: &str) -> Result<Vec<PriceHour>, DataError> {
    check_header(text, PRICE_HEADER, file)?;
    let mut out = Vec::with_capacity(calendar::HOURS);
    let mut expected = calendar::epoch();
    for (i, line) in text.lines().enumerate().skip(1) {
        let line_no = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.trim_end_matches('\r').split(',').collect();
        if f.len() != 5 {
            return Err(DataError::new(
                file,
                line_no,
                format!("{} fields, expected 5", f.len()),
            ));
        }
        let utc = parse_utc(f[0], file, line_no)?;
        if utc != expected {
            return Err(DataError::new(
                file,
                line_no,
                format!(
                    "gap: expected hour {}, found {}",
                    expected.format("%Y-%m-%dT%H:%M:%SZ"),
                    f[0]
                ),
            ));
        }
        let local = DateTime::<FixedOffset>::parse_from_rfc3339(f[1])
            .map_err(|e| DataError::new(file, line_no, format!("local time `{}`: {e}", f[1])))?;
        let stockholm = utc.with_timezone(&Stockholm).fixed_offset();
        if local != stockholm || local.offset() != stockholm.offset() {
            return Err(DataError::new(
                file,
                line_no,
                format!(
                    "local time {} is not {} in Europe/Stockholm",
                    f[1],
                    stockholm.to_rfc3339()
                ),
            ));
        }
        let num = |j: usize, what: &str| -> Result<f64, DataError> {
            let v = f[j].parse::<f64>().map_err(|_| {
                DataError::new(file, line_no, format!("{what} `{}` is not a number", f[j]))
            })?;
            if !v.is_finite() {
                return Err(DataError::new(
                    file,
                    line_no,
                    format!("{what} is not finite"),
                ));
            }
            Ok(v)
        };
        let eur = num(2, "price (EUR/MWh)")?;
        let rate = num(3, "exchange rate (SEK/EUR)")?;
        let sek = num(4, "price (SEK/kWh)")?;
        // The SEK column is derived: EUR/MWh x SEK/EUR / 1000. A mismatch means a unit error.
        if (eur * rate / 1000.0 - sek).abs() > 1e-4 {
            return Err(DataError::new(
                file,
                line_no,
                format!("price {sek} SEK/kWh does not equal {eur} EUR/MWh x {rate} SEK/EUR / 1000"),
            ));
        }
        if out.len() == calendar::HOURS {
            return Err(DataError::new(
                file,
                line_no,
                format!("more than {} hourly rows", calendar::HOURS),
            ));
        }
        out.push(PriceHour {
            eur_per_mwh: eur,
            sek_per_kwh: sek,
        });
        expected += Duration::hours(1);
    }
    if out.len() != calendar::HOURS {
        return Err(DataError::new(
            file,
            out.len() + 2,
            format!(
                "truncated file: {} hourly rows, the 2024 calendar has {}",
                out.len(),
                calendar::HOURS
            ),
        ));
    }
    Ok(out)
}

const CO2_HEADER: &str = "timestamp_utc,carbon_intensity_direct_gCO2eq_per_kWh,carbon_intensity_lifecycle_gCO2eq_per_kWh,carbon_free_energy_percent,renewable_energy_percent,data_estimated";
const CO2_HOURS: usize = 8760;

/// Reads the hourly 2023 grid carbon intensity (life-cycle, gCO₂eq/kWh), UTC hours of 2023.
pub fn load_co2(path: &Path) -> Result<Vec<f64>, DataError> {
    parse_co2(&read(path)?, &path.display().to_string())
}

/// Parses the CO₂ CSV; `file` names the source in error messages.
pub fn parse_co2(text: &str, file: &str) -> Result<Vec<f64>, DataError> {
    check_header(text, CO2_HEADER, file)?;
    let mut out = Vec::with_capacity(CO2_HOURS);
    let mut expected = "2023-01-01T00:00:00Z"
        .parse::<DateTime<Utc>>()
        .expect("valid instant");
    for (i, line) in text.lines().enumerate().skip(1) {
        let line_no = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.trim_end_matches('\r').split(',').collect();
        if f.len() != 6 {
            return Err(DataError::new(
                file,
                line_no,
                format!("{} fields, expected 6", f.len()),
            ));
        }
        let utc = parse_utc(f[0], file, line_no)?;
        if utc != expected {
            return Err(DataError::new(
                file,
                line_no,
                format!(
                    "gap: expected hour {}, found {}",
                    expected.format("%Y-%m-%dT%H:%M:%SZ"),
                    f[0]
                ),
            ));
        }
        let v = f[2].parse::<f64>().map_err(|_| {
            DataError::new(
                file,
                line_no,
                format!("life-cycle intensity `{}` is not a number", f[2]),
            )
        })?;
        if !(0.0..=2000.0).contains(&v) {
            return Err(DataError::new(
                file,
                line_no,
                format!("life-cycle intensity {v} gCO2eq/kWh outside 0..2000"),
            ));
        }
        if out.len() == CO2_HOURS {
            return Err(DataError::new(
                file,
                line_no,
                format!("more than {CO2_HOURS} hourly rows"),
            ));
        }
        out.push(v);
        expected += Duration::hours(1);
    }
    if out.len() != CO2_HOURS {
        return Err(DataError::new(
            file,
            out.len() + 2,
            format!(
                "truncated file: {} hourly rows, 2023 has {CO2_HOURS}",
                out.len()
            ),
        ));
    }
    Ok(out)
}
