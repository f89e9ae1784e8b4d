//! The one reader of `summary.csv`, for the report, the replay and the benchmarks: every
//! column by name, each value checked, each error naming the file, the line and the column.
use std::path::Path;

use super::{RecordError, SummaryRow};

/// The columns every summary has had: the band shares of each follower. The timing and
/// health columns came later and may be missing.
const REQUIRED: [&str; 7] = [
    "rover",
    "leader",
    "in_band_pct",
    "too_far_pct",
    "too_close_pct",
    "ticks",
    "min_distance",
];

/// Reads a `summary.csv` back. Extra columns do no harm; a missing band column, a value that does
/// not parse, a percentage outside 0..100, a fractional tick count or a rover name that
/// no config allows (it becomes a file name) is refused.
pub fn read_summary(path: &Path) -> Result<Vec<SummaryRow>, RecordError> {
    let read = |cause: csv::Error| RecordError::Read {
        path: path.to_path_buf(),
        cause,
    };
    let mut r = csv::Reader::from_path(path).map_err(read)?;
    let headers = r.headers().map_err(read)?.clone();
    for c in REQUIRED {
        if !headers.iter().any(|h| h == c) {
            return Err(RecordError::MissingColumn {
                path: path.to_path_buf(),
                column: c.to_string(),
            });
        }
    }
    let mut rows = Vec::new();
    for record in r.records() {
        let record = record.map_err(read)?;
        let line = record.position().map_or(0, |p| p.line());
        let bad = |column: &str, value: &str, reason: String| RecordError::BadValue {
            path: path.to_path_buf(),
            line,
            column: column.to_string(),
            value: value.to_string(),
            reason,
        };
        let row: SummaryRow = record.deserialize(Some(&headers)).map_err(|e| {
            // The field the error is about, by its column name where csv says which.
            let (column, value) = match e.kind() {
                csv::ErrorKind::Deserialize { err, .. } => err
                    .field()
                    .and_then(|i| {
                        let i = i as usize;
                        Some((headers.get(i)?, record.get(i)?))
                    })
                    .unwrap_or(("?", "")),
                _ => ("?", ""),
            };
            bad(column, value, e.to_string())
        })?;
        check(&row).map_err(|(column, value, reason)| bad(column, &value, reason.into()))?;
        rows.push(row);
    }
    if rows.is_empty() {
        return Err(RecordError::Empty {
            path: path.to_path_buf(),
        });
    }
    Ok(rows)
}

/// What a row must be beyond parsing: names a config allows, shares that are percentages.
fn check(r: &SummaryRow) -> Result<(), (&'static str, String, &'static str)> {
    for (column, name) in [("rover", &r.rover), ("leader", &r.leader)] {
        if !crate::wire::is_valid_instance(name) {
            return Err((
                column,
                name.clone(),
                "not a rover name (ASCII letters, digits, '_' or '-')",
            ));
        }
    }
    for (column, v) in [
        ("in_band_pct", r.in_band_pct),
        ("too_far_pct", r.too_far_pct),
        ("too_close_pct", r.too_close_pct),
    ] {
        if !(0.0..=100.0).contains(&v) {
            return Err((column, v.to_string(), "not a percentage from 0 to 100"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::write_summary;

    fn summary_text(dir: &Path, text: &str) -> std::path::PathBuf {
        let p = dir.join("summary.csv");
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn a_missing_column_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = summary_text(dir.path(), "rover,leader,in_band_pct\nRover,Leader,50\n");
        let e = read_summary(&p).unwrap_err().to_string();
        assert!(e.contains("no column `too_far_pct`"), "{e}");
    }

    #[test]
    fn a_bad_value_names_its_line_and_column() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("good.csv");
        let row = SummaryRow::new(
            "Rover",
            "Leader",
            &crate::band::Tally::default(),
            12.5,
            0.3,
            super::super::GainColumns::of(&crate::control::LawConfig::Seed(Default::default())),
        );
        write_summary(&p, &[row.clone(), row]).unwrap();
        assert_eq!(read_summary(&p).unwrap().len(), 2);
        let text = std::fs::read_to_string(&p).unwrap();
        let header = text.lines().next().unwrap().to_string();
        let line = text.lines().nth(1).unwrap().to_string();
        let ticks = header.split(',').position(|c| c == "ticks").unwrap();
        let pct = header.split(',').position(|c| c == "in_band_pct").unwrap();
        let with = |i: usize, v: &str| {
            let mut f: Vec<&str> = line.split(',').collect();
            f[i] = v;
            format!("{header}\n{}\n", f.join(","))
        };
        let e = read_summary(&summary_text(dir.path(), &with(ticks, "1.5")))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 2") && e.contains("`ticks` = \"1.5\""),
            "{e}"
        );
        let e = read_summary(&summary_text(dir.path(), &with(pct, "101")))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`in_band_pct`") && e.contains("percentage"),
            "{e}"
        );
        let e = read_summary(&summary_text(dir.path(), &with(0, "../etc")))
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a rover name"), "{e}");
        let e = read_summary(&summary_text(dir.path(), &format!("{header}\n")))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no follower"), "{e}");
    }
}
