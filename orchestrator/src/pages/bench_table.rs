//! The pieces the benchmark page ([`super::benchmarks`]) and its later goals
//! ([`super::bench_goals`]) are written with: a Markdown table, a figure in µs, a goal and
//! whether it is met, and a ratio.

use std::fmt::Write as _;

/// `a` ÷ `b`, against a zero `b` as if it were 1.
pub(super) fn over(a: u64, b: u64) -> f64 {
    a as f64 / b.max(1) as f64
}

/// Nanoseconds as microseconds, one decimal.
pub(super) fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1e3)
}

/// A Markdown table under `title`: the header's names, then a row per entry. Columns whose name
/// starts with `<` are left-aligned, the others right-aligned (numbers).
pub(super) fn table(out: &mut String, title: &str, head: &[&str], rows: Vec<Vec<String>>) {
    if rows.is_empty() {
        return;
    }
    let names: Vec<&str> = head.iter().map(|h| h.trim_start_matches('<')).collect();
    let rule: Vec<&str> = head
        .iter()
        .map(|h| if h.starts_with('<') { "---" } else { "---:" })
        .collect();
    let _ = writeln!(out, "\n### {title}\n");
    let _ = writeln!(out, "| {} |", names.join(" | "));
    let _ = writeln!(out, "|{}|", rule.join("|"));
    for row in rows {
        let _ = writeln!(out, "| {} |", row.join(" | "));
    }
}

/// One goal (of the loop-speed issue #12, or of those in [`super::bench_goals`]) and whether
/// the figures meet it.
pub(super) struct Target {
    pub what: String,
    pub figure: String,
    pub met: Option<bool>,
}
