//! Experiments that train many runs and report on them together: the paper's Table 1
//! ([`paper`]: every row, in parallel threads) and one preset over many seeds ([`seeds`]:
//! independent processes, resumable, with statistics across runs from [`stats`]).

pub mod paper;
pub mod seeds;
pub mod stats;

pub use paper::{
    PROTOCOL_NOTES, PaperRow, RowResult, default_out, markdown, paper_rows, run_paper,
};
