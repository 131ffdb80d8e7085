//! The live terminal table: one line per span and phase with a coverage bar, the spacer count, the current
//! sag ± 1σ and the status; redrawn in place on a terminal (ANSI cursor-up), appended only when it changed
//! otherwise (log files, pipes).

use std::io::{IsTerminal, Write};

use crate::span::{SpanResult, SpanStatus};

/// One line of the live table.
#[derive(Debug, Clone, PartialEq)]
pub struct SpanProgress {
    /// Span index (from 1).
    pub span: u32,
    /// Phase label.
    pub phase: String,
    /// Tower ids.
    pub from_tower: String,
    /// Tower ids.
    pub to_tower: String,
    /// Spacers observed so far.
    pub n_spacers: usize,
    /// Share of the span's length covered by observed spacers (0..1).
    pub coverage: f64,
    /// Current sag, m.
    pub sag_m: Option<f64>,
    /// Its 1σ, m.
    pub sigma_m: Option<f64>,
    /// Status label (`waiting` before the first fit).
    pub status: String,
}

impl SpanProgress {
    /// A span with no observations yet.
    pub fn waiting(span: u32, phase: &str, from_tower: &str, to_tower: &str) -> Self {
        Self {
            span,
            phase: phase.to_owned(),
            from_tower: from_tower.to_owned(),
            to_tower: to_tower.to_owned(),
            n_spacers: 0,
            coverage: 0.0,
            sag_m: None,
            sigma_m: None,
            status: "waiting".to_owned(),
        }
    }

    /// Progress from a span result.
    pub fn from_result(
        span: u32,
        phase: &str,
        from_tower: &str,
        to_tower: &str,
        r: &SpanResult,
    ) -> Self {
        let xs = r.points.iter().map(|p| p.x_m);
        let lo = xs.clone().fold(f64::MAX, f64::min);
        let hi = xs.fold(f64::MIN, f64::max);
        let coverage = if r.points.len() >= 2 && r.span_length_m > 0.0 {
            ((hi - lo) / r.span_length_m).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let status =
            if r.status == SpanStatus::Ok && r.flags.contains(&crate::span::SpanFlag::Outliers) {
                "ok+outliers".to_owned()
            } else {
                r.status.label().to_owned()
            };
        Self {
            span,
            phase: phase.to_owned(),
            from_tower: from_tower.to_owned(),
            to_tower: to_tower.to_owned(),
            n_spacers: r.n_spacers,
            coverage,
            sag_m: r.sag_m,
            sigma_m: r.sigma_m,
            status,
        }
    }
}

const BAR: usize = 20;

/// The table as text (header + one line per row), without terminal control codes.
pub fn render_table(rows: &[SpanProgress]) -> String {
    let mut out = String::new();
    out.push_str(
        "span ph  towers          coverage              spacers  sag (m)          status\n",
    );
    for r in rows {
        let filled = ((r.coverage.clamp(0.0, 1.0) * BAR as f64).round() as usize).min(BAR);
        let bar: String = "#".repeat(filled) + &".".repeat(BAR - filled);
        let towers = format!("{}→{}", r.from_tower, r.to_tower);
        let sag = match (r.sag_m, r.sigma_m) {
            (Some(s), Some(sd)) => format!("{s:7.3} ± {sd:.3}"),
            (Some(s), None) => format!("{s:7.3}"),
            _ => "      –".to_owned(),
        };
        out.push_str(&format!(
            "S{:02}  {:<3} {:<15} [{}] {:>3.0}% {:>5}    {:<16} {}\n",
            r.span,
            truncate(&r.phase, 3),
            truncate(&towers, 15),
            bar,
            100.0 * r.coverage.clamp(0.0, 1.0),
            r.n_spacers,
            sag,
            r.status
        ));
    }
    out
}

fn truncate(s: &str, n: usize) -> String {
    s.chars().take(n).collect()
}

/// A table that refreshes in place.
#[derive(Debug)]
pub struct LiveTable<W: Write> {
    out: W,
    ansi: bool,
    lines_drawn: usize,
    last: String,
}

impl LiveTable<std::io::Stdout> {
    /// On standard output, redrawing in place when it is a terminal.
    pub fn stdout() -> Self {
        let out = std::io::stdout();
        let ansi = out.is_terminal();
        Self::new(out, ansi)
    }
}

impl<W: Write> LiveTable<W> {
    /// On `out`; `ansi` redraws in place, otherwise each changed table is appended.
    pub fn new(out: W, ansi: bool) -> Self {
        Self {
            out,
            ansi,
            lines_drawn: 0,
            last: String::new(),
        }
    }

    /// Draw `rows` (nothing happens when the text is unchanged).
    pub fn update(&mut self, rows: &[SpanProgress]) -> std::io::Result<()> {
        let text = render_table(rows);
        if text == self.last {
            return Ok(());
        }
        if self.ansi && self.lines_drawn > 0 {
            // Cursor up over the previous table, then clear to the end of the screen.
            write!(self.out, "\x1b[{}A\r\x1b[J", self.lines_drawn)?;
        }
        self.out.write_all(text.as_bytes())?;
        self.out.flush()?;
        self.lines_drawn = text.lines().count();
        self.last = text;
        Ok(())
    }

    /// The writer back.
    pub fn into_inner(self) -> W {
        self.out
    }
}
