//! The subcommands.

pub mod audit;
pub mod generate;
pub mod reproduce;
pub mod simulate;
