//! The data loaders accept the shipped files and reject damaged copies with a clear error.

use std::path::{Path, PathBuf};

use heatflex_house::data::{self, DataError};
use heatflex_house::weather::{CO2_FILE, PRICE_FILE, WEATHER_FILE};
use heatflex_house::{Dataset, calendar};

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data")
}

fn shipped(file: &str) -> String {
    std::fs::read_to_string(data_dir().join(file)).unwrap()
}

fn damaged(file: &str, edit: impl Fn(Vec<&str>) -> Vec<String>) -> (tempfile::TempDir, PathBuf) {
    let text = shipped(file);
    let lines: Vec<&str> = text.lines().collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(Path::new(file).file_name().unwrap());
    std::fs::write(&path, edit(lines).join("\n")).unwrap();
    (dir, path)
}

fn keep(lines: Vec<&str>) -> Vec<String> {
    lines.into_iter().map(str::to_owned).collect()
}

#[test]
fn shipped_files_load_and_cover_the_calendar() {
    let epw = data::load_epw(&data_dir().join(WEATHER_FILE)).unwrap();
    assert_eq!(epw.hours.len(), 8760);
    assert_eq!(epw.location.latitude_deg, 59.65);
    let mean = epw.hours.iter().map(|h| h.dry_bulb_c).sum::<f64>() / 8760.0;
    assert!((mean - 6.49).abs() < 0.01, "annual mean dry bulb {mean}");
    let prices = data::load_prices(&data_dir().join(PRICE_FILE)).unwrap();
    assert_eq!(prices.len(), calendar::HOURS);
    assert_eq!(prices[0].eur_per_mwh, 29.56);
    let co2 = data::load_co2(&data_dir().join(CO2_FILE)).unwrap();
    assert_eq!(co2.len(), 8760);
    assert_eq!(co2[0], 27.54);
    // The directory loader and the compiled-in copies agree.
    let a = Dataset::from_dir(&data_dir()).unwrap();
    let b = Dataset::embedded().unwrap();
    assert_eq!(*a.weather, *b.weather);
    assert_eq!(*a.signals, *b.signals);
}

fn assert_error(err: DataError, line: usize, words: &str) {
    assert_eq!(err.line, line, "{err}");
    assert!(
        err.problem.contains(words),
        "`{err}` should mention `{words}`"
    );
    assert!(err.to_string().contains(&format!(":{line}: ")), "{err}");
}

#[test]
fn truncated_files_are_rejected() {
    let (_d, p) = damaged(WEATHER_FILE, |l| keep(l[..8 + 100].to_vec()));
    assert_error(
        data::load_epw(&p).unwrap_err(),
        109,
        "truncated file: 100 hourly rows",
    );
    let (_d, p) = damaged(PRICE_FILE, |l| keep(l[..1 + 5000].to_vec()));
    assert_error(
        data::load_prices(&p).unwrap_err(),
        5002,
        "truncated file: 5000",
    );
    let (_d, p) = damaged(CO2_FILE, |l| keep(l[..1 + 10].to_vec()));
    assert_error(data::load_co2(&p).unwrap_err(), 12, "truncated file: 10");
    let (_d, p) = damaged(WEATHER_FILE, |l| keep(l[..3].to_vec()));
    assert_error(
        data::load_epw(&p).unwrap_err(),
        4,
        "header ends before 8 lines",
    );
}

#[test]
fn wrong_headers_are_rejected() {
    let (_d, p) = damaged(PRICE_FILE, |l| {
        let mut v = keep(l);
        v[0] = v[0].replace("price_SEK_per_kWh", "price_SEK_per_MWh");
        v
    });
    let err = data::load_prices(&p).unwrap_err();
    assert_error(err.clone(), 1, "wrong header");
    assert!(err.file.ends_with("se3_2024_hourly.csv"), "{}", err.file);
    let (_d, p) = damaged(CO2_FILE, |l| {
        let mut v = keep(l);
        v[0] = "time,co2".into();
        v
    });
    assert_error(data::load_co2(&p).unwrap_err(), 1, "wrong header");
    let (_d, p) = damaged(WEATHER_FILE, |l| keep(l[1..].to_vec()));
    assert_error(data::load_epw(&p).unwrap_err(), 1, "LOCATION");
}

#[test]
fn gaps_are_rejected() {
    // Remove one hour in the middle of each file.
    let (_d, p) = damaged(WEATHER_FILE, |mut l| {
        l.remove(8 + 1000);
        keep(l)
    });
    assert_error(data::load_epw(&p).unwrap_err(), 8 + 1001, "gap or disorder");
    let (_d, p) = damaged(PRICE_FILE, |mut l| {
        l.remove(2000);
        keep(l)
    });
    assert_error(
        data::load_prices(&p).unwrap_err(),
        2001,
        "gap: expected hour",
    );
    let (_d, p) = damaged(CO2_FILE, |mut l| {
        l.remove(3000);
        keep(l)
    });
    assert_error(data::load_co2(&p).unwrap_err(), 3001, "gap: expected hour");
}

#[test]
fn bad_values_and_zones_are_rejected() {
    // A missing-value code in the weather.
    let (_d, p) = damaged(WEATHER_FILE, |l| {
        let mut v = keep(l);
        let mut f: Vec<String> = v[20].split(',').map(str::to_owned).collect();
        f[6] = "99.9".into();
        v[20] = f.join(",");
        v
    });
    assert_error(data::load_epw(&p).unwrap_err(), 21, "missing-value code");
    // A local time with the wrong offset (summer time in January).
    let (_d, p) = damaged(PRICE_FILE, |l| {
        let mut v = keep(l);
        v[10] = v[10].replace("+01:00", "+02:00");
        v
    });
    assert_error(data::load_prices(&p).unwrap_err(), 11, "Europe/Stockholm");
    // A time stamp that is not UTC.
    let (_d, p) = damaged(CO2_FILE, |l| {
        let mut v = keep(l);
        v[5] = v[5].replacen('Z', "+01:00", 1);
        v
    });
    assert_error(data::load_co2(&p).unwrap_err(), 6, "not in UTC");
}
