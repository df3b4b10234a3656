//! An offer as a reader sees it: with the FlexRequest it answers and the D-prognosis its
//! deviations refer to, and its picture (`crate::plots::offer`).

use super::flex::request_bounds;
use super::prognoses::{day_of, expand_prognosis};
use super::{ServiceError, ServiceResult, Services};
use crate::domain::Owner;
use crate::domain::records::{DPrognosis, FlexOffer, OfferOption, StoredFlexRequest};
use crate::domain::time::IspDay;
use crate::flex::offers::RequestBounds;
use crate::plots::Format;
use crate::plots::offer::{OfferPicture, OfferedProfile};

/// An offer with what its page and picture need.
#[derive(Debug, Clone)]
pub struct OfferView {
    pub offer: FlexOffer,
    pub request: StoredFlexRequest,
    pub prognosis: DPrognosis,
    /// The offer's day, ISP by ISP.
    pub day: IspDay,
    /// The request's ISPs, one by one, requested and available.
    pub bounds: RequestBounds,
}

impl OfferView {
    /// When ISP `n` of the offer's day begins, in the offer's time zone (`HH:MM`).
    pub fn isp_local_start(&self, n: usize) -> String {
        let start = self.day.instant_of(self.day.isp_start_s(n));
        match crate::domain::time::parse_time_zone(&self.offer.time_zone) {
            Some(tz) => start.with_timezone(&tz).format("%H:%M").to_string(),
            None => start.format("%H:%M UTC").to_string(),
        }
    }

    /// The picture of the offer.
    pub fn picture(&self) -> ServiceResult<OfferPicture> {
        let (o, day) = (&self.offer, self.day);
        let prognosis_w = expand_prognosis(&self.prognosis.isps, day.count())?
            .into_iter()
            .map(|w| w as f64)
            .collect();
        let start = day.instant_of(day.start_s);
        let day_start = match crate::domain::time::parse_time_zone(&o.time_zone) {
            Some(tz) => format!(
                "{} ({})",
                start.with_timezone(&tz).format("%Y-%m-%d %H:%M"),
                o.time_zone
            ),
            None => start.format("%Y-%m-%d %H:%M UTC").to_string(),
        };
        Ok(OfferPicture {
            title: format!(
                "offer for {} on {}: demand against the D-prognosis",
                o.congestion_point, o.period
            ),
            isp_s: day.isp_s,
            day_start,
            prognosis_w,
            requested: self
                .bounds
                .requested
                .iter()
                .map(|r| (r.number, r.min_power_w, r.max_power_w))
                .collect(),
            available: self
                .bounds
                .available
                .iter()
                .map(|r| (r.number, r.min_power_w, r.max_power_w))
                .collect(),
            options: o
                .options
                .iter()
                .filter_map(|option| {
                    option.profile.clone().map(|profile| OfferedProfile {
                        label: option_label(option),
                        end_note: format!(
                            "{}: {:+.2} kWh heat, {:+.2} SEK",
                            option.option_reference,
                            option.tradeoffs.end_state.valued_heat_kwh,
                            option.tradeoffs.end_state.restore_cost_sek
                        ),
                        policy: option.policy.clone(),
                        listed: option
                            .isps
                            .iter()
                            .map(|i| i.start as usize)
                            .filter(|n| !self.bounds.requested.iter().any(|r| r.number == *n))
                            .collect(),
                        profile,
                    })
                })
                .collect(),
        })
    }
}

/// How the picture and the page name an option: reference, policy, and the guard's band share.
pub fn option_label(o: &OfferOption) -> String {
    let guard = match o.band_share {
        Some(share) if o.preheat_hours > 0.0 => {
            format!("band {share}, pre-heat {} h", o.preheat_hours)
        }
        Some(share) => format!("band {share}"),
        None => "no guard".into(),
    };
    format!("{}: {}, {guard}", o.option_reference, o.policy)
}

impl Services {
    /// A stored offer with its FlexRequest and D-prognosis.
    pub async fn offer_view(&self, owner: &Owner, id: &str) -> ServiceResult<OfferView> {
        let offer = self.offer(owner, id, None).await?;
        let request = self.flex_request(owner, &offer.flex_request_id).await?;
        let prognosis = self.prognosis(owner, &offer.d_prognosis_id, None).await?;
        let day = day_of(
            offer.period,
            &offer.isp_duration,
            &offer.time_zone,
            "time_zone",
        )?;
        let bounds = request_bounds(&request.request.isps, day.count())?;
        Ok(OfferView {
            offer,
            request,
            prognosis,
            day,
            bounds,
        })
    }

    /// The picture of a stored offer (`file`: `plot.svg` or `plot.png`) and its format.
    pub async fn offer_plot(
        &self,
        owner: &Owner,
        id: &str,
        file: &str,
    ) -> ServiceResult<(Format, Vec<u8>)> {
        let format = file
            .strip_prefix("plot.")
            .and_then(Format::parse)
            .ok_or_else(|| ServiceError::not_found("offer file", file, None))?;
        let picture = self.offer_view(owner, id).await?.picture()?;
        let bytes = self
            .blocking(owner, move || {
                crate::plots::offer::render(&picture, format).map_err(anyhow::Error::msg)
            })
            .await?;
        Ok((format, bytes))
    }
}
