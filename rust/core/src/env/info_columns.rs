//! A batch's `info` as columns: which of the [`StepInfo`] keys a vector env returns
//! (`info_keys=`), and the write of one env's info into row i of each chosen key's column. The
//! batch step calls it where each env steps, on the thread that stepped it, into the numpy
//! buffers the bindings hand in, so nothing is copied twice and no pass runs on one thread.

use super::merge::StepInfo;
use crate::error::{Error, Result};
use crate::names::{one_of, Fields, Value};

/// At least the number of [`StepInfo`]'s fields (16; a test keeps it so), the size of a row's
/// bits on the stack.
const MAX_FIELDS: usize = 32;

/// The kind of one info column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColumnKind {
    F64,
    Bool,
    Int,
}

/// One info column to write, of N rows.
pub enum Column<'a> {
    F64(&'a mut [f64]),
    Bool(&'a mut [bool]),
    Int(&'a mut [i64]),
}

/// The info keys chosen, in the order given.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InfoKeys {
    /// Per column, the index of its field in [`StepInfo`]'s order.
    field: Vec<usize>,
    names: Vec<&'static str>,
    kinds: Vec<ColumnKind>,
}

fn fields() -> Vec<(&'static str, ColumnKind)> {
    let mut out = Vec::new();
    StepInfo::default().visit(&mut |name, v| {
        out.push((
            name,
            match v {
                Value::F64(_) => ColumnKind::F64,
                Value::Bool(_) => ColumnKind::Bool,
                Value::Int(_) => ColumnKind::Int,
            },
        ))
    });
    out
}

impl InfoKeys {
    /// Every key of [`StepInfo`], in its order (the default).
    pub fn all() -> Self {
        let names = StepInfo::names();
        Self::select(&names).expect("StepInfo's own names")
    }

    /// The keys `keys`, in that order. An unknown or repeated key is an error naming `info_keys`.
    pub fn select<S: AsRef<str>>(keys: &[S]) -> Result<Self> {
        let fields = fields();
        let (mut field, mut names, mut kinds) = (Vec::new(), Vec::new(), Vec::new());
        for key in keys {
            let key = key.as_ref();
            let Some(j) = fields.iter().position(|(n, _)| *n == key) else {
                let all: Vec<&str> = fields.iter().map(|(n, _)| *n).collect();
                return Err(Error::param(
                    "info_keys",
                    format!("{key:?}"),
                    format!("names from {}", one_of(&all)),
                ));
            };
            if field.contains(&j) {
                return Err(Error::param(
                    "info_keys",
                    format!("{key:?} (given twice)"),
                    "each name once",
                ));
            }
            field.push(j);
            names.push(fields[j].0);
            kinds.push(fields[j].1);
        }
        Ok(InfoKeys {
            field,
            names,
            kinds,
        })
    }

    /// The chosen keys, in column order.
    pub fn names(&self) -> &[&'static str] {
        &self.names
    }

    /// The kind of each column, in column order.
    pub fn kinds(&self) -> &[ColumnKind] {
        &self.kinds
    }

    /// Checks that `cols` are this selection's columns (in the order of [`Self::names`], each of
    /// its kind) of `rows` rows each: a mismatch is an error naming the column.
    pub fn check_columns(&self, cols: &[Column<'_>], rows: usize) -> Result<()> {
        if cols.len() != self.names.len() {
            return Err(Error::shape(
                "info columns",
                format!("{} columns", cols.len()),
                format!("{}", self.names.len()),
            ));
        }
        for (c, (col, kind)) in cols.iter().zip(&self.kinds).enumerate() {
            let (len, k) = (col.len(), col.kind());
            if len != rows || k != *kind {
                return Err(Error::shape(
                    format!("info column {:?}", self.names[c]),
                    format!("{len} rows of {k:?}"),
                    format!("{rows} rows of {kind:?}"),
                ));
            }
        }
        Ok(())
    }

    /// Writes `info` into row `i` of every column (`cols` as [`Self::check_columns`] accepts,
    /// with more than `i` rows).
    #[inline]
    pub fn write_row(&self, info: &StepInfo, cols: &mut [Column<'_>], i: usize) {
        // The fields' bits first (a closure this small is inlined into every field's call
        // site), then one store per column.
        let mut bits = [0u64; MAX_FIELDS];
        let mut j = 0;
        info.visit(&mut |_, v| {
            bits[j] = v.to_bits();
            j += 1;
        });
        for (col, &j) in cols.iter_mut().zip(&self.field) {
            col.set_bits(i, bits[j]);
        }
    }

    /// Writes row i of `rows` into row i of every column (`cols` in the order of
    /// [`Self::names`], each of `rows.len()` rows and of its kind). A mismatch is an error and
    /// nothing is written.
    pub fn write(&self, rows: &[StepInfo], cols: &mut [Column<'_>]) -> Result<()> {
        self.check_columns(cols, rows.len())?;
        for (i, r) in rows.iter().enumerate() {
            self.write_row(r, cols, i);
        }
        Ok(())
    }
}

impl<'a> Column<'a> {
    pub fn len(&self) -> usize {
        match self {
            Column::F64(x) => x.len(),
            Column::Bool(x) => x.len(),
            Column::Int(x) => x.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn kind(&self) -> ColumnKind {
        match self {
            Column::F64(_) => ColumnKind::F64,
            Column::Bool(_) => ColumnKind::Bool,
            Column::Int(_) => ColumnKind::Int,
        }
    }

    /// Row `i` := the value whose [`Value::to_bits`] are `bits` (of the column's kind, as
    /// [`InfoKeys::check_columns`] ensures).
    #[inline]
    fn set_bits(&mut self, i: usize, bits: u64) {
        match self {
            Column::F64(x) => x[i] = f64::from_bits(bits),
            Column::Bool(x) => x[i] = bits != 0,
            Column::Int(x) => x[i] = bits as i64,
        }
    }

    /// The column cut into consecutive pieces of `size` rows (the last one shorter).
    pub fn into_chunks(self, size: usize) -> Vec<Column<'a>> {
        match self {
            Column::F64(x) => x.chunks_mut(size).map(Column::F64).collect(),
            Column::Bool(x) => x.chunks_mut(size).map(Column::Bool).collect(),
            Column::Int(x) => x.chunks_mut(size).map(Column::Int).collect(),
        }
    }
}

impl Default for InfoKeys {
    fn default() -> Self {
        Self::all()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_of_bits_holds_every_field() {
        assert!(fields().len() <= MAX_FIELDS, "{} fields", fields().len());
    }

    #[test]
    fn unknown_and_repeated_keys_name_info_keys_and_the_value() {
        let e = InfoKeys::select(&["cost", "costs"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("`info_keys`") && e.contains("\"costs\""), "{e}");
        assert!(e.contains("\"collision\""), "{e}");
        let e = InfoKeys::select(&["cost", "cost"]).unwrap_err().to_string();
        assert!(e.contains("`info_keys`") && e.contains("twice"), "{e}");
    }

    #[test]
    fn columns_hold_the_rows_values_in_the_order_asked() {
        let keys = InfoKeys::select(&["collision", "cost", "backup", "u_safe"]).unwrap();
        assert_eq!(keys.names(), ["collision", "cost", "backup", "u_safe"]);
        let rows: Vec<StepInfo> = (0..5)
            .map(|i| {
                let mut s = StepInfo {
                    cost: i as f64 * 0.5,
                    collision: i % 2 == 1,
                    ..StepInfo::default()
                };
                s.filter.backup = 10 - i;
                s.filter.u = -(i as f64);
                s
            })
            .collect();
        let (mut col, mut cost, mut backup, mut u) = ([true; 5], [9.0; 5], [0i64; 5], [9.0; 5]);
        keys.write(
            &rows,
            &mut [
                Column::Bool(&mut col),
                Column::F64(&mut cost),
                Column::Int(&mut backup),
                Column::F64(&mut u),
            ],
        )
        .unwrap();
        assert_eq!(col, [false, true, false, true, false]);
        assert_eq!(cost, [0.0, 0.5, 1.0, 1.5, 2.0]);
        assert_eq!(backup, [10, 9, 8, 7, 6]);
        assert_eq!(u, [0.0, -1.0, -2.0, -3.0, -4.0]);
        // A column of the wrong kind or length is refused before anything is written.
        let mut short = [0.0; 4];
        col = [true; 5];
        assert!(keys
            .write(
                &rows,
                &mut [
                    Column::Bool(&mut col),
                    Column::F64(&mut short),
                    Column::Int(&mut backup),
                    Column::F64(&mut u),
                ],
            )
            .is_err());
        assert_eq!(col, [true; 5]);
        assert_eq!(InfoKeys::all().names(), StepInfo::names().as_slice());
    }
}
