//! The `report` layer: Markdown tables and SVG figures of a pipeline's results.
//!
//! Why a layer of its own: the numbers a reader looks at (seed 001 Table 1,
//! the stair-data success regions, calibration, the supervisor, seed 000
//! Figs. 12–13) come from many stages, and the stages should not know how
//! they are presented. Everything here is a pure function of loaded inputs
//! ([`sections::Inputs`] → [`sections::Report`]), so the same inputs give the
//! same bytes; only [`facts`] (wall times, fingerprints, thread count,
//! commit) varies between runs, and it is kept in its own final section.
//!
//! - [`markdown`]: Markdown tables and number formatting.
//! - [`stats`]: reliability bins, grid cells, per-step summaries.
//! - [`contour`]: marching squares for the p = 0.5 boundary.
//! - [`plot`]: SVG figures drawn with plotters' SVG backend (no font feature:
//!   text is emitted as `<text>` elements and laid out by the viewer).
//! - [`load`]: reads upstream outputs (metrics JSON, Parquet) into [`sections::Inputs`].
//! - [`sections`]: the report's sections, each present only when its inputs are.
//! - [`facts`]: the run-facts section.

pub mod contour;
pub mod facts;
pub mod load;
pub mod markdown;
pub mod plot;
pub mod sections;
pub mod stats;

use std::path::PathBuf;

/// Why a report could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },
    #[error("{path}: column `{column}`: {message}")]
    Column { path: PathBuf, column: String, message: String },
    #[error("figure `{figure}`: {message}")]
    Plot { figure: String, message: String },
    #[error(transparent)]
    Data(#[from] crate::data::DataError),
}
