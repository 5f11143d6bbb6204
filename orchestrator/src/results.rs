//! `formation results`: writes docs/results.md. (filled in below)
use anyhow::Result;
use clap::Args;
#[derive(Args, Debug)]
pub struct ResultsArgs {}
pub fn main(_a: ResultsArgs) -> Result<()> { Ok(()) }
