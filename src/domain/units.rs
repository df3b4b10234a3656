//! Physical quantities as the flexibility messages carry them: power in whole watts (UFTP's
//! integer W), energy in kWh, temperatures in °C.

use super::time::IspDuration;

/// Electric power (W), an integer as in UFTP; in flex messages a deviation from the baseline
/// (positive = more consumption).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Watts(pub i64);

/// Electric energy (kWh).
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Default)]
pub struct KilowattHours(pub f64);

/// A temperature (°C).
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Default)]
pub struct Celsius(pub f64);

impl Watts {
    /// The energy of this power held over one ISP.
    pub fn over(self, isp: IspDuration) -> KilowattHours {
        KilowattHours(self.0 as f64 / 1000.0 * isp.hours())
    }
}

impl KilowattHours {
    /// The mean power that delivers this energy over one ISP, rounded to whole watts.
    pub fn mean_power_over(self, isp: IspDuration) -> Watts {
        Watts((self.0 * 1000.0 / isp.hours()).round() as i64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn power_and_energy_over_an_isp() {
        let quarter = IspDuration::parse("PT15M").unwrap();
        assert_eq!(Watts(2000).over(quarter), KilowattHours(0.5));
        assert_eq!(KilowattHours(0.5).mean_power_over(quarter), Watts(2000));
        assert_eq!(KilowattHours(0.12345).mean_power_over(quarter), Watts(494));
        let hour = IspDuration::parse("PT60M").unwrap();
        assert_eq!(Watts(-500).over(hour), KilowattHours(-0.5));
    }
}
