//! The final per-span table (the paper's Table 7 columns) read back from the ground's `spans.csv`
//! (contract 4), and the accuracy summary of a run.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result, bail};

/// One row of `spans.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct SpanRow {
    pub span: u32,
    pub phase: String,
    pub from_tower: String,
    pub to_tower: String,
    pub true_sag_m: Option<f64>,
    pub sag_m: Option<f64>,
    pub parabola_sag_m: Option<f64>,
    pub error_m: Option<f64>,
    pub error_pct: Option<f64>,
    pub sigma_m: Option<f64>,
    pub n_spacers: u32,
    pub status: String,
}

/// Splits one CSV line (double quotes, doubled inside).
fn split_csv(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => out.push(std::mem::take(&mut cur)),
            _ => cur.push(c),
        }
    }
    out.push(cur);
    out
}

/// Parses `spans.csv` text by its header.
pub fn parse_spans_csv(text: &str) -> Result<Vec<SpanRow>> {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header = split_csv(lines.next().context("spans.csv is empty")?);
    let col = |name: &str| header.iter().position(|h| h.trim() == name);
    let need = |name: &str| col(name).with_context(|| format!("spans.csv has no `{name}` column"));
    let (c_span, c_phase, c_sag) = (need("span")?, need("phase")?, need("sag_m")?);
    let (c_true, c_para, c_sigma) = (
        need("true_sag_m")?,
        need("parabola_sag_m")?,
        need("sigma_m")?,
    );
    let (c_from, c_to, c_n, c_status) = (
        col("from_tower"),
        col("to_tower"),
        col("n_spacers"),
        col("status"),
    );
    let (c_err, c_pct) = (col("error_m"), col("error_pct"));
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let f = split_csv(line);
        let get = |c: Option<usize>| {
            c.and_then(|c| f.get(c))
                .map(|s| s.trim().to_owned())
                .unwrap_or_default()
        };
        let num = |c: Option<usize>| get(c).parse::<f64>().ok().filter(|v| v.is_finite());
        let Ok(span) = get(Some(c_span)).parse::<u32>() else {
            bail!("spans.csv row {}: bad span {:?}", i + 2, get(Some(c_span)));
        };
        let true_sag_m = num(Some(c_true));
        let sag_m = num(Some(c_sag));
        let error_m = num(c_err).or_else(|| Some(sag_m? - true_sag_m?));
        let error_pct = num(c_pct).or_else(|| Some(100.0 * error_m? / true_sag_m?));
        rows.push(SpanRow {
            span,
            phase: get(Some(c_phase)),
            from_tower: get(c_from),
            to_tower: get(c_to),
            true_sag_m,
            sag_m,
            parabola_sag_m: num(Some(c_para)),
            error_m,
            error_pct,
            sigma_m: num(Some(c_sigma)),
            n_spacers: get(c_n).parse().unwrap_or(0),
            status: get(c_status),
        });
    }
    Ok(rows)
}

/// Reads and parses `spans.csv`.
pub fn read_spans_csv(path: &Path) -> Result<Vec<SpanRow>> {
    parse_spans_csv(&std::fs::read_to_string(path)?)
}

fn cell(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "—".to_owned(), |v| format!("{v:.digits$}"))
}

/// The table as text, one line per span and phase.
pub fn format_table(rows: &[SpanRow]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>4} {:>5} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>3}  status",
        "span", "phase", "towers", "true m", "catenary", "parabola", "err m", "err %", "1σ m", "n"
    );
    for r in rows {
        let towers = format!("{}-{}", r.from_tower, r.to_tower);
        let _ = writeln!(
            s,
            "{:>4} {:>5} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>3}  {}",
            r.span,
            r.phase,
            towers,
            cell(r.true_sag_m, 3),
            cell(r.sag_m, 3),
            cell(r.parabola_sag_m, 3),
            cell(r.error_m, 3),
            cell(r.error_pct, 2),
            cell(r.sigma_m, 3),
            r.n_spacers,
            r.status
        );
    }
    s
}

/// Accuracy summary over the rows with a reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Accuracy {
    /// Rows with both a reference and a measurement.
    pub n_measured: usize,
    /// Rows without a measurement.
    pub n_missing: usize,
    /// Mean |error|, m.
    pub mean_abs_error_m: f64,
    /// Largest |error| in %.
    pub max_abs_error_pct: f64,
}

/// Summarises `rows`; `expected` is the number of span × phase rows the scenario has.
pub fn accuracy(rows: &[SpanRow], expected: usize) -> Accuracy {
    let errs: Vec<(f64, f64)> = rows
        .iter()
        .filter_map(|r| Some((r.error_m?, r.error_pct?)))
        .collect();
    let n = errs.len();
    Accuracy {
        n_measured: n,
        n_missing: expected.saturating_sub(n),
        mean_abs_error_m: if n == 0 {
            f64::NAN
        } else {
            errs.iter().map(|e| e.0.abs()).sum::<f64>() / n as f64
        },
        max_abs_error_pct: errs
            .iter()
            .map(|e| e.1.abs())
            .fold(if n == 0 { f64::NAN } else { 0.0 }, f64::max),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_contract_columns_in_any_order_and_empty_reference() {
        let text = "span,phase,from_tower,to_tower,true_sag_m,sag_m,parabola_sag_m,catenary_sag_m,perp_sag_m,\
                    error_m,error_pct,sigma_m,n_spacers,status\n\
                    1,M,S1,S2,2.5,2.51,2.509,2.51,2.49,0.01,0.4,0.02,3,ok\n\
                    2,M,S2,S3,,3.1,3.09,3.1,3.0,,,0.03,3,\"ok, few\"\n";
        let rows = parse_spans_csv(text).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].error_pct, Some(0.4));
        assert_eq!(rows[1].true_sag_m, None);
        assert_eq!(rows[1].error_m, None);
        assert_eq!(rows[1].status, "ok, few");
        let a = accuracy(&rows, 2);
        assert_eq!(a.n_measured, 1);
        assert_eq!(a.n_missing, 1);
        assert!((a.mean_abs_error_m - 0.01).abs() < 1e-12);
        assert!(format_table(&rows).contains("S2-S3"));
    }

    #[test]
    fn rejects_a_file_without_sag_column() {
        assert!(parse_spans_csv("span,phase\n1,M\n").is_err());
    }
}
