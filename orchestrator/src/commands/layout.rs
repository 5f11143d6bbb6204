//! `formation layout`: the layout table of every wire type, read off `ipc-types` itself, so a
//! client in another language can check its structs against the build it talks to.

use anyhow::Result;
use clap::Args;
use serde::Serialize;

#[derive(Args, Debug)]
pub struct LayoutArgs {
    /// Print JSON (the default; `--markdown` prints the tables of docs/ipc.md instead).
    #[arg(long, conflicts_with = "markdown")]
    pub json: bool,
    /// Print the tables of docs/ipc.md.
    #[arg(long)]
    pub markdown: bool,
}

#[derive(Serialize)]
struct Table {
    protocol_version: u32,
    max_scan_hits: usize,
    types: Vec<Type>,
}

#[derive(Serialize)]
struct Type {
    name: &'static str,
    type_name: &'static str,
    size: usize,
    align: usize,
    fields: Vec<Field>,
}

#[derive(Serialize)]
struct Field {
    name: &'static str,
    #[serde(rename = "type")]
    ty: &'static str,
    offset: usize,
    size: usize,
}

/// The layout table as JSON.
pub fn json() -> Result<String> {
    let table = Table {
        protocol_version: ipc_types::PROTOCOL_VERSION,
        max_scan_hits: ipc_types::MAX_SCAN_HITS,
        types: ipc_types::layouts()
            .into_iter()
            .map(|l| Type {
                name: l.name,
                type_name: l.type_name,
                size: l.size,
                align: l.align,
                fields: l
                    .fields
                    .into_iter()
                    .map(|f| Field {
                        name: f.name,
                        ty: f.ty,
                        offset: f.offset,
                        size: f.size,
                    })
                    .collect(),
            })
            .collect(),
    };
    Ok(serde_json::to_string_pretty(&table)?)
}

pub fn main(args: LayoutArgs) -> Result<()> {
    if args.markdown {
        crate::say_part!("{}", ipc_types::layout_markdown());
    } else {
        crate::say!("{}", json()?);
    }
    Ok(())
}
