//! `pair.txt`: for each reference view, its source views ranked by a view-selection score.
//!
//! ```text
//! TOTAL_IMAGE_NUM
//! REF_ID
//! NUM_SOURCES SRC_ID0 SCORE0 SRC_ID1 SCORE1 ...
//! ...
//! ```
//! The usual count is 10 sources, BlendedMVS lists fewer and PatchmatchNet's converter all of
//! them, so any count (even 0) is accepted.

use crate::cam::{parse_f64, shorten, text_lines};
use crate::{IoError, ParseError, write_atomic};
use std::collections::HashSet;
use std::fmt::Write as _;
use std::path::Path;

/// One reference view and its ranked sources `(view id, score)`.
#[derive(Debug, Clone, PartialEq)]
pub struct PairEntry {
    pub ref_id: usize,
    pub sources: Vec<(usize, f64)>,
}

/// The whole `pair.txt`, entries in file order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PairList {
    pub entries: Vec<PairEntry>,
}

impl PairList {
    /// The entry of reference view `ref_id`.
    pub fn get(&self, ref_id: usize) -> Option<&PairEntry> {
        self.entries.iter().find(|e| e.ref_id == ref_id)
    }

    /// The checks the parser makes, for lists built in memory: ids below the view count, no
    /// duplicate references, no self-pairs, no duplicate sources, finite scores.
    pub fn check(&self) -> Result<(), String> {
        let n = self.entries.len();
        let mut seen = HashSet::new();
        for e in &self.entries {
            check_entry(e, n, &mut seen)?;
        }
        Ok(())
    }
}

fn check_entry(e: &PairEntry, total: usize, seen: &mut HashSet<usize>) -> Result<(), String> {
    if e.ref_id >= total {
        return Err(format!(
            "reference view id {} is out of range: expected an id below the view count {total}",
            e.ref_id
        ));
    }
    if !seen.insert(e.ref_id) {
        return Err(format!("reference view {} is listed twice", e.ref_id));
    }
    let mut sources = HashSet::new();
    for &(id, score) in &e.sources {
        if id >= total {
            return Err(format!(
                "view {} lists source view {id}, which is out of range: expected an id below the view count {total}",
                e.ref_id
            ));
        }
        if id == e.ref_id {
            return Err(format!("view {} lists itself as a source view", e.ref_id));
        }
        if !sources.insert(id) {
            return Err(format!("view {} lists source view {id} twice", e.ref_id));
        }
        if !score.is_finite() {
            return Err(format!(
                "view {} has a non-finite score {score} for source view {id}",
                e.ref_id
            ));
        }
    }
    Ok(())
}

fn parse_id(token: &str, line: usize, what: &str) -> Result<usize, ParseError> {
    token.parse::<usize>().map_err(|_| {
        ParseError::at(
            line,
            format!(
                "expected {what} (a non-negative integer), found '{}'",
                shorten(token)
            ),
        )
    })
}

fn single_id(text: &str, line: usize, what: &str) -> Result<usize, ParseError> {
    let tokens: Vec<&str> = text.split_whitespace().collect();
    match tokens.as_slice() {
        [t] => parse_id(t, line, what),
        _ => Err(ParseError::at(
            line,
            format!("expected one number ({what}), found {}", tokens.len()),
        )),
    }
}

/// Parses a `pair.txt`. Blank lines are skipped (they carry no meaning); counts, ids and
/// scores are checked, each error naming its 1-based line.
pub fn parse_pair(text: &str) -> Result<PairList, ParseError> {
    let all = text_lines(text);
    let last_line = all.len();
    let mut lines = all.into_iter().filter(|(_, l)| !l.trim().is_empty());
    let (line, header) = lines.next().ok_or_else(|| {
        ParseError::at(
            1,
            "expected the number of views (TOTAL_IMAGE_NUM), found an empty file",
        )
    })?;
    let total = single_id(header, line, "the number of views TOTAL_IMAGE_NUM")?;
    let mut entries = Vec::new();
    let mut seen = HashSet::new();
    while let Some((line, ref_text)) = lines.next() {
        if entries.len() == total {
            return Err(ParseError::at(
                line,
                format!("the header says {total} views, but more entries follow"),
            ));
        }
        let ref_id = single_id(ref_text, line, "a reference view id")?;
        let (sline, stext) = lines.next().ok_or_else(|| {
            ParseError::at(
                last_line + 1,
                format!("unexpected end of file: expected the source list of view {ref_id} (NUM_SOURCES ID SCORE ...)"),
            )
        })?;
        let tokens: Vec<&str> = stext.split_whitespace().collect();
        let Some((first, rest)) = tokens.split_first() else {
            return Err(ParseError::at(
                sline,
                "expected the number of source views, found nothing",
            ));
        };
        let count = parse_id(first, sline, "the number of source views")?;
        let listed = rest.len();
        if count.checked_mul(2) != Some(listed) {
            return Err(ParseError::at(
                sline,
                format!(
                    "view {ref_id}: expected {count} (id, score) pairs after the source count, found {listed} numbers"
                ),
            ));
        }
        let mut sources = Vec::with_capacity(count);
        for pair in rest.chunks_exact(2) {
            let id = parse_id(pair[0], sline, "a source view id")?;
            let score = parse_f64(pair[1], sline, "a view-selection score")?;
            sources.push((id, score));
        }
        let entry = PairEntry { ref_id, sources };
        check_entry(&entry, total, &mut seen).map_err(|m| {
            // A bad reference id is on its own line; anything else is on the source line.
            let at = if entry.ref_id >= total || m.starts_with("reference") {
                line
            } else {
                sline
            };
            ParseError::at(at, m)
        })?;
        entries.push(entry);
    }
    if entries.len() != total {
        return Err(ParseError::at(
            last_line + 1,
            format!(
                "unexpected end of file: the header says {total} views, found {} entries",
                entries.len()
            ),
        ));
    }
    Ok(PairList { entries })
}

/// The 1-based `(reference line, source line)` of each entry of a parseable `pair.txt`, so that
/// later checks (a source naming a view without a camera) can point at the line.
pub(crate) fn entry_lines(text: &str) -> Vec<(usize, usize)> {
    let lines: Vec<usize> = text_lines(text)
        .into_iter()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(n, _)| n)
        .skip(1)
        .collect();
    lines.chunks_exact(2).map(|c| (c[0], c[1])).collect()
}

/// Reads and parses a `pair.txt`.
pub fn read_pair(path: &Path) -> Result<PairList, IoError> {
    let text = crate::error::read_text(path)?;
    parse_pair(&text).map_err(|e| IoError::parse(path, e))
}

/// The text of a `pair.txt`, scores in shortest round-trip form.
pub fn format_pair(pairs: &PairList) -> String {
    let mut s = format!("{}\n", pairs.entries.len());
    for e in &pairs.entries {
        let _ = write!(s, "{}\n{}", e.ref_id, e.sources.len());
        for (id, score) in &e.sources {
            let _ = write!(s, " {id} {score}");
        }
        s.push('\n');
    }
    s
}

/// Writes a `pair.txt` atomically, refusing a list the parser would refuse.
pub fn write_pair(path: &Path, pairs: &PairList) -> Result<(), IoError> {
    pairs.check().map_err(|m| IoError::invalid(path, m))?;
    let text = format_pair(pairs);
    write_atomic(path, |w| w.write_all(text.as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn parses_a_small_list() {
        let t = "3\n0\n2 1 1520.5 2 30.25\n1\n1 0 7\r\n\n2\n0\n\n";
        let p = parse_pair(t).unwrap();
        assert_eq!(p.entries.len(), 3);
        assert_eq!(
            p.entries[0],
            PairEntry {
                ref_id: 0,
                sources: vec![(1, 1520.5), (2, 30.25)]
            }
        );
        assert_eq!(p.entries[1].sources, vec![(0, 7.0)]);
        assert!(p.entries[2].sources.is_empty());
        assert_eq!(p.get(1).unwrap().sources[0].0, 0);
        assert!(p.get(3).is_none());
    }

    fn err(t: &str) -> ParseError {
        parse_pair(t).unwrap_err()
    }

    #[test]
    fn errors_name_lines() {
        let cases: [(&str, usize, &str); 10] = [
            ("", 1, "empty file"),
            ("2\n0\n1 1 1.0\n", 4, "header says 2 views, found 1 entries"),
            ("1\n0\n0\n1\n0\n", 4, "more entries follow"),
            (
                "2\n0\n2 1 1.0\n1\n1 0 1\n",
                3,
                "expected 2 (id, score) pairs after the source count, found 2 numbers",
            ),
            (
                "2\n0\n1 5 1.0\n1\n1 0 1\n",
                3,
                "source view 5, which is out of range",
            ),
            (
                "2\n7\n1 1 1.0\n1\n1 0 1\n",
                2,
                "reference view id 7 is out of range",
            ),
            ("2\n0\n1 0 1.0\n1\n1 0 1\n", 3, "lists itself"),
            ("2\n0\n1 1 1.0\n0\n1 1 1\n", 4, "listed twice"),
            ("2\n0\n1 1 nan\n1\n1 0 1\n", 3, "finite"),
            ("2\n0\n", 3, "source list of view 0"),
        ];
        for (t, line, needle) in cases {
            let e = err(t);
            assert_eq!(e.line, Some(line), "{t:?}: {e}");
            assert!(e.message.contains(needle), "{t:?}: {e} lacks {needle}");
        }
    }

    #[test]
    fn file_errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("pair.txt");
        std::fs::write(&p, "2\n0\n1 9 1.0\n1\n1 0 1\n").unwrap();
        let e = read_pair(&p).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}:3: view 0 lists source view 9", p.display())),
            "{e}"
        );
        let bad = PairList {
            entries: vec![PairEntry {
                ref_id: 0,
                sources: vec![(0, 1.0)],
            }],
        };
        assert!(
            write_pair(&p, &bad)
                .unwrap_err()
                .to_string()
                .contains("lists itself")
        );
    }

    fn pair_list() -> impl Strategy<Value = PairList> {
        (1usize..12).prop_flat_map(|n| {
            let entry = |r: usize| {
                (
                    prop::collection::vec(0..n, 0..n),
                    prop::collection::vec(prop::num::f64::NORMAL | prop::num::f64::ZERO, n),
                )
                    .prop_map(move |(ids, scores)| {
                        let mut seen = HashSet::new();
                        let sources = ids
                            .into_iter()
                            .filter(|&i| i != r && seen.insert(i))
                            .zip(scores)
                            .collect();
                        PairEntry { ref_id: r, sources }
                    })
            };
            (0..n)
                .map(entry)
                .collect::<Vec<_>>()
                .prop_shuffle()
                .prop_map(|entries| PairList { entries })
        })
    }

    proptest! {
        #[test]
        fn round_trip_is_exact(p in pair_list()) {
            let back = parse_pair(&format_pair(&p)).unwrap();
            prop_assert_eq!(&back, &p);
            for (a, b) in back.entries.iter().zip(&p.entries) {
                for (x, y) in a.sources.iter().zip(&b.sources) {
                    prop_assert_eq!(x.1.to_bits(), y.1.to_bits());
                }
            }
        }

        #[test]
        fn garbage_never_panics(t in "[0-9 .\\n\\-e]{0,100}") {
            let _ = parse_pair(&t);
        }
    }

    #[test]
    fn write_then_read_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/pair.txt");
        let list = parse_pair("2\n1\n1 0 0.125\n0\n1 1 3\n").unwrap();
        write_pair(&p, &list).unwrap();
        assert_eq!(read_pair(&p).unwrap(), list);
    }
}
