//! An offer as an HTML page (`GET /v1/flex-offers/{id}` with `Accept: text/html`): what was
//! requested, the options side by side (price and its parts, delivery, energy, cost, CO₂,
//! comfort, the state each leaves the house in and its value, what each changes after the day),
//! the power each option offers per ISP against the request's bounds, and the offer's picture.
//! Server-side HTML from a `maud` template, no script: every text is escaped by construction.

use maud::{DOCTYPE, Markup, html};

use crate::domain::records::{OfferOption, Shaping, Tradeoffs};
use crate::service::{OfferView, option_label};

/// Links the page embeds (signed, so an `<img>` loads without a token).
pub struct PageLinks {
    pub png: String,
    pub svg: String,
}

/// A signed number with a real minus sign, `decimals` after the point.
fn signed(value: f64, decimals: usize) -> String {
    let text = format!("{:+.*}", decimals, value);
    text.replacen('-', "\u{2212}", 1)
}

const STYLE: &str = "body{font-family:'DejaVu Sans',sans-serif;margin:24px;color:#222}\
table{border-collapse:collapse;margin:12px 0}\
th,td{border:1px solid #bbb;padding:4px 10px;text-align:right}\
th[scope=row]{text-align:left;background:#f4f4f4}\
thead th{background:#e8eef6}\
tr.requested th,tr.requested td.bounds{background:#e6f2e6}\
code{font-size:90%}\
figure{margin:16px 0}";

/// A row of the options table: a label and one cell per option.
struct Row {
    label: String,
    cell: Box<dyn Fn(&OfferOption) -> String>,
}

fn row(label: impl Into<String>, cell: impl Fn(&OfferOption) -> String + 'static) -> Row {
    Row {
        label: label.into(),
        cell: Box::new(cell),
    }
}

/// A trade-off as a signed number.
fn delta(label: &str, f: fn(&Tradeoffs) -> f64, decimals: usize) -> Row {
    row(label, move |x| signed(f(&x.tradeoffs), decimals))
}

/// The rows of the options table, in order.
fn option_rows(currency: &str) -> Vec<Row> {
    vec![
        row("policy", |x| x.policy.clone()),
        row("share of the comfort band the guard may use", |x| {
            x.band_share.map_or("no guard".into(), |s| format!("{s}"))
        }),
        row("pre-heating before the first requested ISP (h)", |x| {
            format!("{}", x.preheat_hours)
        }),
        row(format!("price ({currency})"), |x| format!("{:.4}", x.price)),
        row("\u{2026} aggregator's margin", |x| {
            format!("{:.4}", x.price_components.margin_sek)
        }),
        row("\u{2026} household's electricity over the horizon", |x| {
            signed(x.price_components.household_cost_sek, 4)
        }),
        row("\u{2026} heat still borrowed at the horizon's end", |x| {
            signed(x.price_components.borrowed_heat_sek, 4)
        }),
        row("\u{2026} discomfort", |x| {
            signed(x.price_components.comfort_sek, 4)
        }),
        row("\u{2026} CO\u{2082}", |x| {
            signed(x.price_components.co2_sek, 4)
        }),
        row("requested ISPs delivered", |x| {
            format!(
                "{} of {}",
                x.tradeoffs.delivered_isps, x.tradeoffs.requested_isps
            )
        }),
        row("flexibility delivered (kWh)", |x| {
            format!("{:.3}", x.tradeoffs.delivered_kwh)
        }),
        row(
            "energy in the requested window (kWh), D-prognosis in brackets",
            |x| {
                format!(
                    "{:.3} ({:.3})",
                    x.tradeoffs.window_energy_kwh, x.tradeoffs.prognosis_window_energy_kwh
                )
            },
        ),
        delta(
            "\u{394} energy in the window (kWh)",
            |t| t.delta_energy_window_kwh,
            3,
        ),
        delta(
            "\u{394} energy over the horizon (kWh)",
            |t| t.delta_energy_horizon_kwh,
            3,
        ),
        delta(
            "\u{394} household cost, borrowed heat valued (SEK)",
            |t| t.delta_cost_sek,
            3,
        ),
        delta(
            "\u{394} CO\u{2082}, borrowed heat valued (kg)",
            |t| t.delta_co2_kg,
            3,
        ),
        delta(
            "\u{394} discomfort outside the band (K\u{b7}h)",
            |t| t.delta_discomfort_kh,
            3,
        ),
        delta(
            "\u{394} mean indoor temperature (K)",
            |t| t.delta_mean_indoor_k,
            3,
        ),
        row(
            "lowest indoor temperature (\u{b0}C), without requests in brackets",
            |x| {
                format!(
                    "{:.2} ({:.2})",
                    x.tradeoffs.min_indoor_c, x.tradeoffs.baseline_min_indoor_c
                )
            },
        ),
        row("horizon (h)", |x| {
            format!("{:.2}", x.tradeoffs.horizon_hours)
        }),
        row(
            "at its end: \u{394} indoor / \u{394} tank (K, averaged)",
            |x| {
                let e = &x.tradeoffs.end_state;
                format!(
                    "{} / {}",
                    signed(e.delta_indoor_k, 3),
                    signed(e.delta_tank_k, 3)
                )
            },
        ),
        row("at its end: \u{394} stored heat (kWh)", |x| {
            let e = &x.tradeoffs.end_state;
            let settled = if e.settled { "back" } else { "still borrowed" };
            format!("{} ({settled})", signed(e.delta_stored_heat_kwh, 3))
        }),
        row("restoring it: electricity (kWh) at COP, cost (SEK)", |x| {
            let e = &x.tradeoffs.end_state;
            format!(
                "{} at {:.2}, {}",
                signed(e.restore_electricity_kwh, 3),
                e.cop,
                signed(e.restore_cost_sek, 3)
            )
        }),
        row("after the period: energy (kWh), peak (W), until", |x| {
            x.after_period.map_or("nothing".into(), |a| {
                format!(
                    "{}, {}, {}",
                    signed(a.energy_kwh, 3),
                    signed(a.peak_w as f64, 0),
                    a.ends_at.format("%Y-%m-%d %H:%M")
                )
            })
        }),
        row("Available bounds kept by", |x| match x.shaping {
            Shaping::None => "the option itself".into(),
            Shaping::Capped => format!(
                "the guard's cap in {} ISP{}",
                x.shaped_isps.len(),
                if x.shaped_isps.len() == 1 { "" } else { "s" }
            ),
        }),
    ]
}

/// An ISP's bounds in the request (W) and whether it is requested.
type ListedBounds = Option<(f64, f64, bool)>;

/// Every ISP the request asks for or an option offers, in order: (number, its bounds and
/// whether requested, if the request lists it).
fn isp_rows(view: &OfferView) -> Vec<(usize, ListedBounds)> {
    let b = &view.bounds;
    let mut numbers: Vec<usize> = b
        .requested
        .iter()
        .map(|r| r.number)
        .chain(
            view.offer
                .options
                .iter()
                .flat_map(|o| o.isps.iter().map(|i| i.start as usize)),
        )
        .collect();
    numbers.sort_unstable();
    numbers.dedup();
    numbers
        .into_iter()
        .map(|n| {
            let requested = b.requested.iter().find(|r| r.number == n);
            let available = b.available.iter().find(|r| r.number == n);
            let bounds = requested
                .map(|r| (r.min_power_w, r.max_power_w, true))
                .or(available.map(|r| (r.min_power_w, r.max_power_w, false)));
            (n, bounds)
        })
        .collect()
}

/// The power an option offers in ISP `n` (W), if it lists it.
fn power_at(o: &OfferOption, n: usize) -> Option<i64> {
    o.isps
        .iter()
        .find(|i| (i.start..i.start + i.duration).contains(&(n as i64)))
        .map(|i| i.power)
}

/// The page of an offer.
pub fn render(view: &OfferView, links: &PageLinks) -> String {
    let o = &view.offer;
    let options = &o.options;
    let labels: Vec<String> = options.iter().map(option_label).collect();
    let local_time = |n: usize| view.isp_local_start(n);
    let page: Markup = html! {
        (DOCTYPE)
        html lang="en" {
            head {
                meta charset="utf-8";
                title { "FlexOffer " (o.id) }
                style { (maud::PreEscaped(STYLE)) }
            }
            body {
                h1 { "FlexOffer for " (o.congestion_point) " on " (o.period) }
                p id="summary" {
                    "Offer " code { (o.id) } " answers FlexRequest "
                    code { (o.flex_request_message_id) }
                    " (" (view.bounds.requested.len()) " requested ISPs of " (o.isp_duration)
                    ", time zone " (o.time_zone) "). Deviations refer to D-prognosis "
                    code { (o.d_prognosis_id) } ". Buildings: " (o.buildings.join(", "))
                    ". Valid until "
                    (o.expiration_date_time.format("%Y-%m-%d %H:%M:%S %:z").to_string())
                    "; prices in " (o.currency) "."
                }
                @if let Some(start) = &o.twin_start {
                    p { "The twins started the day from: " (start) "." }
                }
                @if let Some(s) = &o.signals {
                    p { "Weather: " (s.weather) "; prices: " (s.price) "; CO\u{2082}: " (s.co2) "." }
                }
                h2 { "Options" }
                p {
                    "Trade-offs are against each policy's own run without requests over the \
                     horizon; the horizon runs until the heat an option borrowed from the house \
                     is back, and what is still borrowed at its end is valued as the electricity \
                     that restores it (in the cost, the CO\u{2082} and the price)."
                }
                table id="options" {
                    thead { tr {
                        th {}
                        @for option in options { th scope="col" { (option.option_reference) } }
                    } }
                    tbody {
                        @for r in option_rows(&o.currency) {
                            tr {
                                th scope="row" { (r.label) }
                                @for option in options { td { ((r.cell)(option)) } }
                            }
                        }
                    }
                }
                h2 { "Picture" }
                figure {
                    img id="plot" src=(links.png) width="1200" height="800"
                        alt={ "Demand and indoor temperature of " (labels.join("; ")) " against the D-prognosis and the request's bounds" };
                    figcaption {
                        "Above: the D-prognosis, the request's bounds (requested and available) \
                         and each option's demand, its listed ISPs after the requested ones \
                         marked. Below: indoor temperature with each option and with its policy \
                         without requests, and the comfort band. Also as "
                        a href=(links.svg) { "SVG" } "."
                    }
                }
                h2 { "Power per ISP (W, deviation from the D-prognosis)" }
                p {
                    "Every ISP an option changes is listed, before the requested ones (a \
                     pre-heating) and after them (the recovery), with the request's bounds; \
                     requested ISPs are shaded. An empty cell: the option does not change that \
                     ISP."
                }
                table id="isps" {
                    thead { tr {
                        th { "ISP" } th { "starts" } th { "disposition" } th { "bounds" }
                        @for option in options { th scope="col" { (option.option_reference) } }
                    } }
                    tbody {
                        @for (n, bounds) in isp_rows(view) {
                            tr class=[bounds.filter(|b| b.2).map(|_| "requested")] {
                                th scope="row" { (n) }
                                td { (local_time(n)) }
                                td { (match bounds { Some((_, _, true)) => "Requested", Some(_) => "Available", None => "not listed" }) }
                                td class="bounds" {
                                    (bounds.map_or(String::new(), |(lo, hi, _)| format!("{} \u{2026} {}", signed(lo, 0), signed(hi, 0))))
                                }
                                @for option in options {
                                    td { (power_at(option, n).map_or(String::new(), |w| signed(w as f64, 0))) }
                                }
                            }
                        }
                    }
                }
            }
        }
    };
    page.into_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minus_signs_are_real_and_markup_escapes_record_text() {
        assert_eq!(signed(-1.5, 1), "\u{2212}1.5");
        assert_eq!(signed(0.25, 2), "+0.25");
        let text = "<b a=\"x\">&'";
        let markup = html! { p { (text) } }.into_string();
        assert_eq!(markup, "<p>&lt;b a=&quot;x&quot;&gt;&amp;'</p>");
    }
}
