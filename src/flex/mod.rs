//! Flexibility logic: the twin of a building on a day, D-prognoses, and offers with their
//! trade-offs and prices. No HTTP and no storage here.

mod bounded;
pub mod offers;
pub mod signals;
pub mod twin;
