//! A CSV file held in memory and read by column name: other branches may add columns, so
//! nothing here depends on a column's position.
use std::path::{Path, PathBuf};

use super::AnalysisError;

pub struct Table {
    path: PathBuf,
    headers: csv::StringRecord,
    rows: Vec<csv::StringRecord>,
}

/// A column of a [`Table`], found by name.
#[derive(Debug, Clone, Copy)]
pub struct Column {
    index: usize,
}

impl Table {
    pub fn read(path: &Path) -> Result<Table, AnalysisError> {
        let csv_err = |cause| AnalysisError::Csv {
            path: path.to_path_buf(),
            cause,
        };
        let file = std::fs::File::open(path).map_err(|cause| AnalysisError::Read {
            path: path.to_path_buf(),
            cause,
        })?;
        let mut rdr = csv::Reader::from_reader(std::io::BufReader::new(file));
        let headers = rdr.headers().map_err(csv_err)?.clone();
        let rows = rdr
            .records()
            .collect::<Result<Vec<_>, _>>()
            .map_err(csv_err)?;
        Ok(Table {
            path: path.to_path_buf(),
            headers,
            rows,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn len(&self) -> usize {
        self.rows.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    pub fn column(&self, name: &str) -> Result<Column, AnalysisError> {
        self.optional_column(name)
            .ok_or_else(|| AnalysisError::MissingColumn {
                path: self.path.clone(),
                column: name.to_string(),
            })
    }

    pub fn optional_column(&self, name: &str) -> Option<Column> {
        self.headers
            .iter()
            .position(|h| h.trim() == name)
            .map(|index| Column { index })
    }

    fn column_name(&self, c: Column) -> String {
        self.headers.get(c.index).unwrap_or("?").to_string()
    }

    /// Line number in the file of data row `row` (the header is line 1).
    fn line(&self, row: usize) -> u64 {
        self.rows[row]
            .position()
            .map_or(row as u64 + 2, |p| p.line())
    }

    pub fn text(&self, row: usize, c: Column) -> &str {
        self.rows[row].get(c.index).unwrap_or("").trim()
    }

    /// A finite number within +-1e9, or an error naming the file, line, column and value.
    /// Nothing a run records comes near the bound; past it the plots' ranges overflow.
    pub fn number(&self, row: usize, c: Column) -> Result<f64, AnalysisError> {
        let text = self.text(row, c);
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() && v.abs() <= 1e9 => Ok(v),
            Ok(v) if v.is_finite() => Err(self.bad(row, c, "beyond +-1e9")),
            _ => Err(self.bad(row, c, "not a finite number")),
        }
    }

    pub fn bad(&self, row: usize, c: Column, reason: &'static str) -> AnalysisError {
        AnalysisError::BadValue {
            path: self.path.clone(),
            line: self.line(row),
            column: self.column_name(c),
            value: self.text(row, c).to_string(),
            reason,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_by_name_in_any_order_with_extras() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.csv");
        std::fs::write(&p, "extra,b,a\nx,2.5,1\ny,nan,3\nz,1.7e308,4\n").unwrap();
        let t = Table::read(&p).unwrap();
        let a = t.column("a").unwrap();
        let b = t.column("b").unwrap();
        assert_eq!(t.len(), 3);
        let huge = t.number(2, b).unwrap_err().to_string();
        assert!(huge.contains("beyond"), "{huge}");
        assert_eq!(t.number(0, a).unwrap(), 1.0);
        assert_eq!(t.number(0, b).unwrap(), 2.5);
        let e = t.number(1, b).unwrap_err().to_string();
        assert!(
            e.contains("line 3") && e.contains("`b`") && e.contains("nan"),
            "{e}"
        );
        let e = t.column("zz").err().unwrap().to_string();
        assert!(e.contains("no column `zz`"), "{e}");
    }

    #[test]
    fn ragged_rows_are_an_error_not_a_panic() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.csv");
        std::fs::write(&p, "a,b\n1\n").unwrap();
        assert!(Table::read(&p).is_err());
    }
}
