//! The table that puts our results and a baseline's side by side.

use crate::report::{Case, CaseResult, How, Kind, Report, Tape};

/// `1234 ms` below 10 s, `12.3 s` above.
pub fn fmt_time(ms: f64) -> String {
    if ms < 10.0 {
        format!("{ms:.1} ms")
    } else if ms < 10_000.0 {
        format!("{ms:.0} ms")
    } else {
        format!("{:.1} s", ms / 1e3)
    }
}

fn fmt_rss(mb: Option<f64>) -> String {
    mb.map_or_else(|| "n/a".to_string(), |m| format!("{m:.0}"))
}

fn fmt_how(r: &CaseResult) -> String {
    match (r.how, r.reps) {
        (How::Run, Some(n)) => format!("run x{n}"),
        (How::Run, None) => "run".into(),
        (How::Est, _) => "est".into(),
    }
}

/// `ours / theirs` as `3.21x`, prefixed `~` when either side is an estimate.
fn fmt_ratio(ours: Option<f64>, theirs: Option<f64>, estimated: bool) -> String {
    match (ours, theirs) {
        (Some(a), Some(b)) if b > 0.0 && a.is_finite() => {
            format!("{}{:.2}x", if estimated { "~" } else { "" }, a / b)
        }
        _ => "n/a".into(),
    }
}

/// Aligned Markdown table.
pub fn render_table(headers: &[&str], rows: &[Vec<String>]) -> String {
    let mut widths: Vec<usize> = headers.iter().map(|h| h.chars().count()).collect();
    for row in rows {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(cell.chars().count());
        }
    }
    let line = |cells: Vec<&str>| -> String {
        let mut s = String::from("|");
        for (cell, w) in cells.iter().zip(&widths) {
            let pad = w - cell.chars().count();
            s.push(' ');
            s.push_str(cell);
            s.push_str(&" ".repeat(pad));
            s.push_str(" |");
        }
        s
    };
    let mut out = line(headers.to_vec());
    out.push('\n');
    out.push('|');
    for w in &widths {
        out.push_str(&"-".repeat(w + 2));
        out.push('|');
    }
    out.push('\n');
    for row in rows {
        out.push_str(&line(row.iter().map(String::as_str).collect()));
        out.push('\n');
    }
    out
}

/// The results table in the order of `cases`; with a baseline, its time, RSS, how and the
/// ratios awmvs / baseline beside ours (`~` marks a ratio involving an estimate).
pub fn table(cases: &[Case], ours: &Report, baseline: Option<&Report>) -> String {
    let mut headers = vec![
        "kind",
        "W x H",
        "D",
        "V",
        "tape",
        "time",
        "peak RSS MiB",
        "peak heap MiB",
        "how",
    ];
    if baseline.is_some() {
        headers.extend([
            "PyTorch time",
            "PyTorch RSS MiB",
            "PyTorch how",
            "time ratio",
            "RSS ratio",
        ]);
    }
    headers.push("note");
    let mut rows = Vec::new();
    for case in cases {
        let key = case.key();
        let Some(r) = ours.cases.get(&key) else {
            continue;
        };
        let tape = match (case.kind, r.tape) {
            (Kind::Infer, _) => "streaming",
            (Kind::Train, Some(Tape::Checkpointed)) => "ckpt",
            (Kind::Train, _) => "plain",
        };
        let mut row = vec![
            case.kind.to_string(),
            format!("{}x{}", case.width, case.height),
            case.depths.to_string(),
            case.views.to_string(),
            tape.to_string(),
            fmt_time(r.ms),
            fmt_rss(r.rss_mb),
            fmt_rss(r.heap_mb),
            fmt_how(r),
        ];
        if let Some(base) = baseline {
            match base.cases.get(&key) {
                Some(b) => {
                    let est = r.how == How::Est || b.how == How::Est;
                    row.extend([
                        fmt_time(b.ms),
                        fmt_rss(b.rss_mb),
                        fmt_how(b),
                        fmt_ratio(Some(r.ms), Some(b.ms), est),
                        fmt_ratio(r.rss_mb, b.rss_mb, est),
                    ]);
                }
                None => row.extend(["-", "-", "absent", "n/a", "n/a"].map(String::from)),
            }
        }
        row.push(r.note.clone());
        rows.push(row);
    }
    render_table(&headers, &rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::cases;
    use crate::report::fixtures::report;

    #[test]
    fn times_are_formatted_in_ms_or_s() {
        assert_eq!(fmt_time(3.25), "3.2 ms");
        assert_eq!(fmt_time(512.4), "512 ms");
        assert_eq!(fmt_time(12_345.0), "12.3 s");
    }

    #[test]
    fn table_aligns_and_shows_ratios_against_the_baseline() {
        let all = cases(3);
        let ours = report("awmvs", &all, 300.0, How::Run);
        let mut torch = report("pytorch", &all, 100.0, How::Run);
        torch.cases.get_mut(&all[1].key()).unwrap().how = How::Est;
        torch.cases.remove(&all[2].key());
        let t = table(&all, &ours, Some(&torch));
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 2 + all.len(), "{t}");
        let width = lines[0].chars().count();
        assert!(lines.iter().all(|l| l.chars().count() == width), "{t}");
        assert!(lines[0].contains("PyTorch time") && lines[0].contains("time ratio"));
        assert!(
            lines[1].starts_with("|--") && !lines[1].contains(' '),
            "{t}"
        );
        assert!(lines[2].contains("| 3.00x"), "{t}");
        assert!(lines[3].contains("~3.00x"), "{t}");
        assert!(lines[4].contains("absent"), "{t}");
        assert!(
            lines[2].contains("run x3") && lines[2].contains("plain"),
            "{t}"
        );
        assert!(lines[6].contains("streaming"), "{t}");

        let alone = table(&all, &ours, None);
        assert!(!alone.contains("PyTorch"));
    }
}
