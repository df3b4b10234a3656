//! Sun position and irradiance on the house's vertical window planes.
//!
//! Sun position: Spencer's (1971) series for declination and the equation of time, as given in
//! Duffie & Beckman, *Solar Engineering of Thermal Processes*, 4th ed., §1.5–1.6. Irradiance on a
//! vertical plane: beam from the direct normal irradiance and the angle of incidence, isotropic sky
//! diffuse (view factor ½), and ground-reflected irradiance with a fixed albedo (view factor ½)
//! (Duffie & Beckman §2.15, the isotropic-sky model).

use std::f64::consts::PI;

/// Orientation of the window planes, by their outward normal's azimuth from south.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Facade {
    South = 0,
    East = 1,
    West = 2,
    North = 3,
}

impl Facade {
    pub const ALL: [Facade; 4] = [Facade::South, Facade::East, Facade::West, Facade::North];

    /// Azimuth of the outward normal, degrees from south, west positive.
    pub fn azimuth_deg(self) -> f64 {
        match self {
            Facade::South => 0.0,
            Facade::East => -90.0,
            Facade::West => 90.0,
            Facade::North => 180.0,
        }
    }
}

/// Sun position: cosine of the zenith angle and azimuth (radians from south, west positive).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SunPosition {
    pub cos_zenith: f64,
    pub azimuth_rad: f64,
}

/// Sun position at a moment given as the day of year (1-based) and the local standard time in
/// hours (0..24), for a site at `latitude_deg`/`longitude_deg` (east positive) whose standard time
/// is `utc_offset_h` hours ahead of UTC.
pub fn sun_position(
    day_of_year: u32,
    standard_time_h: f64,
    latitude_deg: f64,
    longitude_deg: f64,
    utc_offset_h: f64,
) -> SunPosition {
    let b = 2.0 * PI * (day_of_year as f64 - 1.0) / 365.0;
    let declination = 0.006918 - 0.399912 * b.cos() + 0.070257 * b.sin()
        - 0.006758 * (2.0 * b).cos()
        + 0.000907 * (2.0 * b).sin()
        - 0.002697 * (3.0 * b).cos()
        + 0.00148 * (3.0 * b).sin();
    let equation_of_time_min = 229.2
        * (0.000075 + 0.001868 * b.cos()
            - 0.032077 * b.sin()
            - 0.014615 * (2.0 * b).cos()
            - 0.04089 * (2.0 * b).sin());
    let solar_time_h = standard_time_h
        + (4.0 * (longitude_deg - 15.0 * utc_offset_h) + equation_of_time_min) / 60.0;
    let hour_angle = (15.0 * (solar_time_h - 12.0)).to_radians();
    let lat = latitude_deg.to_radians();
    let cos_zenith =
        lat.cos() * declination.cos() * hour_angle.cos() + lat.sin() * declination.sin();
    let sin_zenith = (1.0 - cos_zenith * cos_zenith).max(0.0).sqrt();
    let azimuth_rad = if sin_zenith < 1e-9 {
        0.0
    } else {
        let c = ((cos_zenith * lat.sin() - declination.sin()) / (sin_zenith * lat.cos()))
            .clamp(-1.0, 1.0);
        c.acos().copysign(hour_angle)
    };
    SunPosition {
        cos_zenith,
        azimuth_rad,
    }
}

/// Total irradiance (W/m²) on a vertical plane facing `facade`, from the hour's global
/// horizontal, direct normal and diffuse horizontal irradiance and the sun position.
pub fn vertical_irradiance(
    facade: Facade,
    sun: SunPosition,
    ghi: f64,
    dni: f64,
    dhi: f64,
    ground_albedo: f64,
) -> f64 {
    let beam = if sun.cos_zenith > 0.0 {
        let sin_zenith = (1.0 - sun.cos_zenith * sun.cos_zenith).sqrt();
        let cos_incidence =
            sin_zenith * (sun.azimuth_rad - facade.azimuth_deg().to_radians()).cos();
        dni * cos_incidence.max(0.0)
    } else {
        0.0
    };
    beam + 0.5 * dhi + 0.5 * ground_albedo * ghi
}

/// Solar constant (W/m²), the value Duffie & Beckman use (§1.2; 1367 W/m², WRC).
pub const SOLAR_CONSTANT_W_M2: f64 = 1367.0;

/// Below this cosine of the zenith angle (sun under about 3.7° high) the clearness index is
/// meaningless (a small extraterrestrial irradiance in the denominator): the hour's global
/// irradiance is taken as all diffuse.
pub const LOW_SUN_COS_ZENITH: f64 = 0.065;

/// Extraterrestrial irradiance on a horizontal plane (W/m²) on `day_of_year` with the sun at
/// `cos_zenith` (Duffie & Beckman eq. 1.4.1b and 1.10.1).
pub fn extraterrestrial_horizontal(day_of_year: u32, cos_zenith: f64) -> f64 {
    let eccentricity = 1.0 + 0.033 * (2.0 * PI * day_of_year as f64 / 365.0).cos();
    SOLAR_CONSTANT_W_M2 * eccentricity * cos_zenith.max(0.0)
}

/// Diffuse fraction of global horizontal irradiance at clearness index `kt`: the Erbs, Klein &
/// Duffie (1982) correlation (Solar Energy 28(4), 293–302), as Duffie & Beckman eq. 2.10.1 give it.
pub fn erbs_diffuse_fraction(kt: f64) -> f64 {
    if kt <= 0.22 {
        1.0 - 0.09 * kt
    } else if kt <= 0.80 {
        0.9511 - 0.1604 * kt + 4.388 * kt.powi(2) - 16.638 * kt.powi(3) + 12.336 * kt.powi(4)
    } else {
        0.165
    }
}

/// Direct normal and diffuse horizontal irradiance (W/m²) of an hour that has only its global
/// horizontal irradiance `ghi`, split by [`erbs_diffuse_fraction`] at the sun position `sun` (the
/// middle of the hour) on `day_of_year`. With the sun too low ([`LOW_SUN_COS_ZENITH`]) all of it
/// is diffuse. The clearness index is capped at 1 (a measured hour can exceed the
/// extraterrestrial value under broken clouds).
pub fn erbs_split(ghi: f64, sun: SunPosition, day_of_year: u32) -> (f64, f64) {
    if ghi <= 0.0 {
        return (0.0, 0.0);
    }
    if sun.cos_zenith < LOW_SUN_COS_ZENITH {
        return (0.0, ghi);
    }
    let kt = (ghi / extraterrestrial_horizontal(day_of_year, sun.cos_zenith)).min(1.0);
    let dhi = erbs_diffuse_fraction(kt) * ghi;
    ((ghi - dhi) / sun.cos_zenith, dhi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noon_sun_height_at_equinox_and_solstice() {
        // Stockholm Arlanda, solar noon ≈ 12:00 − 11.8 min − EoT (local standard time).
        let (lat, lon, tz) = (59.65, 17.95, 1.0);
        let max_height = |day: u32| {
            (0..2400)
                .map(|i| sun_position(day, i as f64 / 100.0, lat, lon, tz).cos_zenith)
                .fold(f64::MIN, f64::max)
                .acos()
                .to_degrees()
        };
        // Winter solstice: zenith = latitude + 23.44°; summer: latitude − 23.44°.
        assert!((max_height(355) - (lat + 23.44)).abs() < 0.3);
        assert!((max_height(172) - (lat - 23.44)).abs() < 0.3);
    }

    #[test]
    fn south_facade_gets_the_noon_beam() {
        let sun = sun_position(355, 11.8, 59.65, 17.95, 1.0);
        let south = vertical_irradiance(Facade::South, sun, 100.0, 500.0, 50.0, 0.2);
        let north = vertical_irradiance(Facade::North, sun, 100.0, 500.0, 50.0, 0.2);
        // Sun 7° high: beam on the south wall ≈ 500·cos(7°).
        assert!(south > 450.0, "{south}");
        assert!((north - (25.0 + 10.0)).abs() < 1e-9, "{north}");
    }

    #[test]
    fn the_erbs_split_keeps_the_global_irradiance_and_follows_the_clearness() {
        // A clear June noon at Arlanda: mostly beam; an overcast one: nearly all diffuse.
        let sun = sun_position(172, 12.5, 59.65, 17.95, 1.0);
        let g0 = extraterrestrial_horizontal(172, sun.cos_zenith);
        for (kt, max_diffuse_share) in [(0.75, 0.25), (0.15, 1.0)] {
            let ghi = kt * g0;
            let (dni, dhi) = erbs_split(ghi, sun, 172);
            assert!((dni * sun.cos_zenith + dhi - ghi).abs() < 1e-9);
            assert!(dhi / ghi <= max_diffuse_share, "kt {kt}: {}", dhi / ghi);
            assert!(dhi / ghi >= 0.16);
        }
        // The correlation is continuous at its knots.
        for kt in [0.22, 0.80] {
            let (a, b) = (
                erbs_diffuse_fraction(kt - 1e-9),
                erbs_diffuse_fraction(kt + 1e-9),
            );
            assert!((a - b).abs() < 2e-3, "{kt}: {a} {b}");
        }
        // Sun below the horizon at mid-hour (a December 08:00 hour): all diffuse.
        let dawn = sun_position(355, 8.5, 59.65, 17.95, 1.0);
        assert_eq!(erbs_split(20.0, dawn, 355), (0.0, 20.0));
    }
}
