//! The subcommands.

pub mod audit;
pub mod bench;
pub mod export;
pub mod frequencies;
pub mod generate;
pub mod merge;
pub mod reproduce;
pub mod simulate;
pub mod validity_map;
