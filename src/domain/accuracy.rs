//! How well D-prognoses forecast what the meter then measured, ISP by ISP: the mean absolute
//! error, the bias (positive: the prognosis said more than was used) and the weighted absolute
//! percentage error, over the ISPs the history covers.

use serde::Serialize;

/// A prognosis held against the history, over `isps` covered ISPs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct Accuracy {
    pub isps: usize,
    /// Mean |forecast − actual| per ISP (W).
    pub mae_w: f64,
    /// Mean (forecast − actual) per ISP (W).
    pub bias_w: f64,
    /// Σ|forecast − actual| / Σ|actual| (0..; `None` when nothing was used).
    pub wape: Option<f64>,
    pub forecast_kwh: f64,
    pub actual_kwh: f64,
    /// Σ|actual| over the ISPs (W), kept to combine `wape` exactly.
    #[serde(skip)]
    abs_actual_w: f64,
}

impl Accuracy {
    /// From each ISP's forecast (W) and actual (W, `None`: not covered), ISPs of `isp_s` s.
    pub fn of(pairs: impl IntoIterator<Item = (f64, Option<f64>)>, isp_s: i64) -> Self {
        let covered: Vec<(f64, f64)> = pairs
            .into_iter()
            .filter_map(|(f, a)| Some((f, a?)))
            .collect();
        let n = covered.len();
        if n == 0 {
            return Self::default();
        }
        let kwh = |w: f64| w * isp_s as f64 / 3.6e6;
        let abs_err: f64 = covered.iter().map(|(f, a)| (f - a).abs()).sum();
        let abs_actual: f64 = covered.iter().map(|(_, a)| a.abs()).sum();
        Self {
            isps: n,
            mae_w: abs_err / n as f64,
            bias_w: covered.iter().map(|(f, a)| f - a).sum::<f64>() / n as f64,
            wape: (abs_actual > 0.0).then(|| abs_err / abs_actual),
            forecast_kwh: covered.iter().map(|(f, _)| kwh(*f)).sum(),
            actual_kwh: covered.iter().map(|(_, a)| kwh(*a)).sum(),
            abs_actual_w: abs_actual,
        }
    }

    /// Several days' (or buildings') accuracy as one, each ISP weighing the same.
    pub fn combine<'a>(parts: impl IntoIterator<Item = &'a Accuracy>) -> Self {
        let mut total = Self::default();
        let (mut abs_err, mut err) = (0.0, 0.0);
        for p in parts {
            total.isps += p.isps;
            abs_err += p.mae_w * p.isps as f64;
            err += p.bias_w * p.isps as f64;
            total.forecast_kwh += p.forecast_kwh;
            total.actual_kwh += p.actual_kwh;
            total.abs_actual_w += p.abs_actual_w;
        }
        if total.isps > 0 {
            total.mae_w = abs_err / total.isps as f64;
            total.bias_w = err / total.isps as f64;
            total.wape = (total.abs_actual_w > 0.0).then(|| abs_err / total.abs_actual_w);
        }
        total
    }
}

/// The `q`-quantile (0..1) of `values` by linear interpolation between order statistics, `None`
/// for none.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let at = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (at.floor() as usize, at.ceil() as usize);
    Some(v[lo] + (v[hi] - v[lo]) * (at - lo as f64))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_are_over_the_covered_isps_and_combine_as_one_series() {
        let a = Accuracy::of(
            [(1000.0, Some(800.0)), (500.0, None), (0.0, Some(400.0))],
            900,
        );
        assert_eq!(a.isps, 2);
        assert_eq!(a.mae_w, 300.0);
        assert_eq!(a.bias_w, -100.0);
        assert_eq!(a.wape, Some(0.5));
        assert!((a.forecast_kwh - 0.25).abs() < 1e-12);
        assert!((a.actual_kwh - 0.3).abs() < 1e-12);
        let b = Accuracy::of([(600.0, Some(600.0)), (600.0, Some(600.0))], 900);
        let both = Accuracy::combine([&a, &b]);
        let one = Accuracy::of(
            [
                (1000.0, Some(800.0)),
                (0.0, Some(400.0)),
                (600.0, Some(600.0)),
                (600.0, Some(600.0)),
            ],
            900,
        );
        assert_eq!(both, one);
        assert_eq!(Accuracy::of([(1.0, None)], 900), Accuracy::default());
    }

    #[test]
    fn a_quantile_interpolates_between_order_statistics() {
        let v = [4.0, 1.0, 3.0, 2.0];
        assert_eq!(quantile(&v, 0.0), Some(1.0));
        assert_eq!(quantile(&v, 0.5), Some(2.5));
        assert_eq!(quantile(&v, 1.0), Some(4.0));
        assert_eq!(quantile(&[], 0.5), None);
    }
}
