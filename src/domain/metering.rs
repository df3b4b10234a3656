//! UFTP Metering (AGR → DSO): one message per connection and day, its ISPs' metered values, sent
//! again as a new revision when the history of that day is corrected (`docs/settlement.md`).

use std::fmt;
use std::str::FromStr;

use sha2::{Digest, Sha256};

/// A metering point's id: an 18-digit GS1 Global Service Relation Number (Swedish metering points
/// are GSRNs), its last digit the GS1 check digit of the first 17.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Gsrn(String);

impl Gsrn {
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The UFTP `EAN` attribute: `E` and the 18 digits. The 3.1.0 XSD's EANType says `E` and 16
    /// digits; the shapeshifter-uftp package and the Java library take 18 (docs/uftp.md).
    pub fn uftp_ean(&self) -> String {
        format!("E{}", self.0)
    }
}

/// The GS1 check digit of `digits` (weights 3 and 1 from the right, starting with 3).
fn gs1_check_digit(digits: &[u8]) -> u8 {
    let sum: u32 = digits
        .iter()
        .rev()
        .enumerate()
        .map(|(i, d)| u32::from(*d) * if i % 2 == 0 { 3 } else { 1 })
        .sum();
    ((10 - sum % 10) % 10) as u8
}

impl FromStr for Gsrn {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        if s.len() != 18 || !s.bytes().all(|b| b.is_ascii_digit()) {
            return Err(format!("`{s}` is not 18 digits (a GSRN metering point id)"));
        }
        let digits: Vec<u8> = s.bytes().map(|b| b - b'0').collect();
        let expected = gs1_check_digit(&digits[..17]);
        if digits[17] != expected {
            return Err(format!(
                "`{s}` fails the GS1 check digit (the last digit would be {expected})"
            ));
        }
        Ok(Self(s.to_owned()))
    }
}

impl fmt::Display for Gsrn {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// One day's metered values of a connection, as a Metering message carries them: per ISP, from
/// the first, the average power in kW and the imported energy in kWh. The heat pump's sub-meter
/// never exports, so there is no ExportEnergy profile; a negative average (a meter correction
/// gone wrong) is kept in the Power profile and counts as no import.
#[derive(Debug, Clone, PartialEq)]
pub struct MeteredDay {
    /// `Power` profile values, kW with 3 decimals (whole watts).
    pub power_kw: Vec<String>,
    /// `ImportEnergy` profile values, kWh with 4 decimals.
    pub import_kwh: Vec<String>,
}

impl MeteredDay {
    /// From the ISP-average powers (W) of a day of `isp_s`-second ISPs.
    pub fn of(powers_w: &[f64], isp_s: i64) -> Self {
        let hours = isp_s as f64 / 3600.0;
        Self {
            power_kw: powers_w
                .iter()
                .map(|w| decimal(w.round() / 1000.0, 3))
                .collect(),
            import_kwh: powers_w
                .iter()
                .map(|w| decimal(w.max(0.0) / 1000.0 * hours, 4))
                .collect(),
        }
    }

    /// What a revision is compared by: a new revision goes out only when this changes.
    pub fn digest(&self) -> String {
        let mut h = Sha256::new();
        for (p, e) in self.power_kw.iter().zip(&self.import_kwh) {
            h.update(p.as_bytes());
            h.update(b";");
            h.update(e.as_bytes());
            h.update(b"\n");
        }
        format!("{:x}", h.finalize())
    }
}

/// One revision of a Metering message heatflex sent.
#[derive(Debug, Clone, PartialEq)]
pub struct MeteringSent {
    pub dso_domain: String,
    pub building_id: String,
    pub ean: String,
    /// The local day, `YYYY-MM-DD`.
    pub period: String,
    pub revision: i64,
    pub digest: String,
    pub message_id: String,
    pub created_at: String,
    /// The DSO's MeteringResponse (`Accepted`, `Rejected`), once it came.
    pub result: Option<String>,
    pub rejection_reason: Option<String>,
}

/// `v` with `places` decimals, never `-0.000`.
fn decimal(v: f64, places: usize) -> String {
    let text = format!("{v:.places$}");
    if text
        .trim_start_matches('-')
        .bytes()
        .all(|b| b == b'0' || b == b'.')
    {
        format!("{:.places$}", 0.0)
    } else {
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A GSRN with its check digit completed.
    fn complete(first17: &str) -> String {
        let digits: Vec<u8> = first17.bytes().map(|b| b - b'0').collect();
        format!("{first17}{}", gs1_check_digit(&digits))
    }

    #[test]
    fn a_gsrn_is_18_digits_with_the_gs1_check_digit() {
        // The check digit of GS1's SSCC example, 37610425002123456 → 9.
        assert_eq!(complete("37610425002123456"), "376104250021234569");
        let ok: Gsrn = "376104250021234569".parse().unwrap();
        assert_eq!(ok.uftp_ean(), "E376104250021234569");
        for bad in [
            "376104250021234560",
            "37610425002123456",
            "3761042500212345699",
            "37610425002123456a",
            "",
        ] {
            assert!(bad.parse::<Gsrn>().is_err(), "{bad}");
        }
    }

    #[test]
    fn metered_values_are_kw_and_kwh_per_isp_and_a_change_changes_the_digest() {
        let day = MeteredDay::of(&[1200.4, 0.0, -0.2, 3000.0], 900);
        assert_eq!(day.power_kw, ["1.200", "0.000", "0.000", "3.000"]);
        assert_eq!(day.import_kwh, ["0.3001", "0.0000", "0.0000", "0.7500"]);
        let corrected = MeteredDay::of(&[1200.4, 0.0, -0.2, 2000.0], 900);
        assert_ne!(day.digest(), corrected.digest());
        assert_eq!(
            day.digest(),
            MeteredDay::of(&[1200.3, 0.0, 0.0, 3000.0], 900).digest()
        );
    }
}
