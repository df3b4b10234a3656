//! An offer as an HTML page (`GET /v1/flex-offers/{id}` with `Accept: text/html`): what was
//! requested, the options side by side (price, delivery, energy, cost, CO₂, comfort), the power
//! each option offers per requested ISP against the requested range, and the offer's picture.
//! Plain server-side HTML, no script; every text from a record is escaped.

use std::fmt::Write;

use crate::domain::records::OfferOption;
use crate::service::{OfferView, option_label};

/// Links the page embeds (signed, so an `<img>` loads without a token).
pub struct PageLinks {
    pub png: String,
    pub svg: String,
}

/// Escapes text for HTML content and attribute values.
fn esc(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// A signed number with a real minus sign, `decimals` after the point.
fn signed(value: f64, decimals: usize) -> String {
    let text = format!("{:+.*}", decimals, value);
    text.replacen('-', "\u{2212}", 1)
}

/// One row of the options table: a label and a cell per option.
fn row(
    out: &mut String,
    label: &str,
    options: &[OfferOption],
    cell: impl Fn(&OfferOption) -> String,
) {
    let _ = write!(out, "<tr><th scope=\"row\">{}</th>", esc(label));
    for o in options {
        let _ = write!(out, "<td>{}</td>", esc(&cell(o)));
    }
    out.push_str("</tr>\n");
}

const STYLE: &str = "body{font-family:'DejaVu Sans',sans-serif;margin:24px;color:#222}\
table{border-collapse:collapse;margin:12px 0}\
th,td{border:1px solid #bbb;padding:4px 10px;text-align:right}\
th[scope=row]{text-align:left;background:#f4f4f4}\
thead th{background:#e8eef6}\
code{font-size:90%}\
figure{margin:16px 0}";

/// The page of an offer.
pub fn render(view: &OfferView, links: &PageLinks) -> String {
    let o = &view.offer;
    let mut out = String::new();
    let _ = write!(
        out,
        "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <title>FlexOffer {id}</title><style>{STYLE}</style></head><body>\n\
         <h1>FlexOffer for {cp} on {period}</h1>\n",
        id = esc(&o.id),
        cp = esc(&o.congestion_point),
        period = o.period,
    );
    let _ = writeln!(
        out,
        "<p id=\"summary\">Offer <code>{id}</code> answers FlexRequest <code>{msg}</code> \
         ({n} requested ISPs of {isp}, time zone {tz}). Deviations refer to D-prognosis \
         <code>{dp}</code>. Buildings: {buildings}. Valid until {until}; prices in {currency}.</p>",
        id = esc(&o.id),
        msg = esc(&o.flex_request_message_id),
        n = view.requested.len(),
        isp = esc(&o.isp_duration),
        tz = esc(&o.time_zone),
        dp = esc(&o.d_prognosis_id),
        buildings = esc(&o.buildings.join(", ")),
        until = esc(&o
            .expiration_date_time
            .format("%Y-%m-%d %H:%M:%S %:z")
            .to_string()),
        currency = esc(&o.currency),
    );
    if let Some(start) = &o.twin_start {
        let _ = writeln!(
            out,
            "<p>The twins started the day from: {}.</p>",
            esc(start)
        );
    }
    if let Some(s) = &o.signals {
        let _ = writeln!(
            out,
            "<p>Weather: {}; prices: {}; CO\u{2082}: {}.</p>",
            esc(&s.weather),
            esc(&s.price),
            esc(&s.co2)
        );
    }
    out.push_str("<h2>Options</h2>\n<table id=\"options\"><thead><tr><th></th>");
    for option in &o.options {
        let _ = write!(
            out,
            "<th scope=\"col\">{}</th>",
            esc(&option.option_reference)
        );
    }
    out.push_str("</tr></thead><tbody>\n");
    let options = &o.options;
    let t = |f: fn(&crate::domain::records::Tradeoffs) -> f64, d: usize| {
        move |x: &OfferOption| signed(f(&x.tradeoffs), d)
    };
    row(&mut out, "policy", options, |x| x.policy.clone());
    row(
        &mut out,
        "share of the comfort band the guard may use",
        options,
        |x| x.band_share.map_or("no guard".into(), |s| format!("{s}")),
    );
    row(
        &mut out,
        "pre-heating before the first requested ISP (h)",
        options,
        |x| format!("{}", x.preheat_hours),
    );
    row(&mut out, &format!("price ({})", o.currency), options, |x| {
        format!("{:.4}", x.price)
    });
    row(&mut out, "requested ISPs delivered", options, |x| {
        format!(
            "{} of {}",
            x.tradeoffs.delivered_isps, x.tradeoffs.requested_isps
        )
    });
    row(&mut out, "flexibility delivered (kWh)", options, |x| {
        format!("{:.3}", x.tradeoffs.delivered_kwh)
    });
    row(
        &mut out,
        "energy in the requested window (kWh), D-prognosis in brackets",
        options,
        |x| {
            format!(
                "{:.3} ({:.3})",
                x.tradeoffs.window_energy_kwh, x.tradeoffs.prognosis_window_energy_kwh
            )
        },
    );
    row(
        &mut out,
        "\u{394} energy in the window (kWh)",
        options,
        t(|t| t.delta_energy_window_kwh, 3),
    );
    row(
        &mut out,
        "\u{394} energy over the horizon (kWh)",
        options,
        t(|t| t.delta_energy_horizon_kwh, 3),
    );
    row(
        &mut out,
        "\u{394} household cost (SEK)",
        options,
        t(|t| t.delta_cost_sek, 3),
    );
    row(
        &mut out,
        "\u{394} CO\u{2082} (kg)",
        options,
        t(|t| t.delta_co2_kg, 3),
    );
    row(
        &mut out,
        "\u{394} discomfort outside the band (K\u{b7}h)",
        options,
        t(|t| t.delta_discomfort_kh, 3),
    );
    row(
        &mut out,
        "\u{394} mean indoor temperature (K)",
        options,
        t(|t| t.delta_mean_indoor_k, 3),
    );
    row(
        &mut out,
        "lowest indoor temperature (\u{b0}C), without requests in brackets",
        options,
        |x| {
            format!(
                "{:.2} ({:.2})",
                x.tradeoffs.min_indoor_c, x.tradeoffs.baseline_min_indoor_c
            )
        },
    );
    row(&mut out, "horizon (h)", options, |x| {
        format!("{:.2}", x.tradeoffs.horizon_hours)
    });
    out.push_str("</tbody></table>\n");

    out.push_str(
        "<h2>Power per requested ISP (W, deviation from the D-prognosis)</h2>\n\
         <table id=\"isps\"><thead><tr><th>ISP</th><th>requested range</th>",
    );
    for option in options {
        let _ = write!(
            out,
            "<th scope=\"col\">{}</th>",
            esc(&option.option_reference)
        );
    }
    out.push_str("</tr></thead><tbody>\n");
    for r in &view.requested {
        let _ = write!(
            out,
            "<tr><th scope=\"row\">{}</th><td>{} \u{2026} {}</td>",
            r.number,
            signed(r.min_power_w, 0),
            signed(r.max_power_w, 0)
        );
        for option in options {
            let power = option
                .isps
                .iter()
                .find(|i| (i.start..i.start + i.duration).contains(&(r.number as i64)))
                .map(|i| signed(i.power as f64, 0))
                .unwrap_or_default();
            let _ = write!(out, "<td>{}</td>", esc(&power));
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</tbody></table>\n");

    let labels: Vec<String> = options.iter().map(option_label).collect();
    let _ = write!(
        out,
        "<h2>Picture</h2>\n<figure><img id=\"plot\" src=\"{png}\" width=\"1200\" height=\"800\" \
         alt=\"Demand and indoor temperature of {labels} against the D-prognosis and the requested range\">\
         <figcaption>Above: the D-prognosis, the requested range of each requested ISP and each \
         option's demand. Below: indoor temperature with each option and with its policy without \
         requests, and the comfort band. Also as <a href=\"{svg}\">SVG</a>.</figcaption></figure>\n\
         </body></html>\n",
        png = esc(&links.png),
        svg = esc(&links.svg),
        labels = esc(&labels.join("; ")),
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn record_text_is_escaped_and_minus_signs_are_real() {
        assert_eq!(esc("<b a=\"x\">&'"), "&lt;b a=&quot;x&quot;&gt;&amp;&#39;");
        assert_eq!(signed(-1.5, 1), "\u{2212}1.5");
        assert_eq!(signed(0.25, 2), "+0.25");
    }
}
