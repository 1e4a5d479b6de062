//! A batch's `info` as columns: which of the [`StepInfo`] keys a vector env returns
//! (`info_keys=`), and one pass over the rows that writes each chosen key into its own column
//! (the bindings hand in numpy buffers, so nothing is copied twice).

use super::merge::StepInfo;
use crate::error::{Error, Result};
use crate::names::{one_of, Fields, Value};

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
    /// Per field of [`StepInfo`] (in its order), the column it goes to, if chosen.
    slot: Vec<Option<usize>>,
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
        let mut slot = vec![None; fields.len()];
        let (mut names, mut kinds) = (Vec::new(), Vec::new());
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
            if slot[j].is_some() {
                return Err(Error::param(
                    "info_keys",
                    format!("{key:?} (given twice)"),
                    "each name once",
                ));
            }
            slot[j] = Some(names.len());
            names.push(fields[j].0);
            kinds.push(fields[j].1);
        }
        Ok(InfoKeys { slot, names, kinds })
    }

    /// The chosen keys, in column order.
    pub fn names(&self) -> &[&'static str] {
        &self.names
    }

    /// The kind of each column, in column order.
    pub fn kinds(&self) -> &[ColumnKind] {
        &self.kinds
    }

    /// Writes row i of `rows` into row i of every column (`cols` in the order of [`Self::names`],
    /// each of `rows.len()` rows and of its kind); `scratch` is reused from call to call. A
    /// mismatch is an error and nothing is written.
    pub fn write(
        &self,
        rows: &[StepInfo],
        cols: &mut [Column<'_>],
        scratch: &mut Vec<u64>,
    ) -> Result<()> {
        if cols.len() != self.names.len() {
            return Err(Error::shape(
                "info columns",
                format!("{} columns", cols.len()),
                format!("{}", self.names.len()),
            ));
        }
        for (c, (col, kind)) in cols.iter().zip(&self.kinds).enumerate() {
            let (len, k) = match col {
                Column::F64(x) => (x.len(), ColumnKind::F64),
                Column::Bool(x) => (x.len(), ColumnKind::Bool),
                Column::Int(x) => (x.len(), ColumnKind::Int),
            };
            if len != rows.len() || k != *kind {
                return Err(Error::shape(
                    format!("info column {:?}", self.names[c]),
                    format!("{len} rows of {k:?}"),
                    format!("{} rows of {kind:?}", rows.len()),
                ));
            }
        }
        if self.names.is_empty() {
            return Ok(());
        }
        // Every field's bits row by row (a branch-free push per field, into reused scratch),
        // then each chosen column by striding: cheaper than matching each field to its column.
        let k = self.slot.len();
        let bits = &mut *scratch;
        bits.clear();
        bits.reserve(rows.len() * k);
        for r in rows {
            r.visit(&mut |_, v| bits.push(v.to_bits()));
        }
        for (j, c) in self.slot.iter().enumerate() {
            let Some(c) = *c else { continue };
            let field = bits.iter().skip(j).step_by(k);
            match &mut cols[c] {
                Column::F64(x) => x
                    .iter_mut()
                    .zip(field)
                    .for_each(|(x, b)| *x = f64::from_bits(*b)),
                Column::Bool(x) => x.iter_mut().zip(field).for_each(|(x, b)| *x = *b != 0),
                Column::Int(x) => x.iter_mut().zip(field).for_each(|(x, b)| *x = *b as i64),
            }
        }
        Ok(())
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
            &mut Vec::new(),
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
                &mut Vec::new(),
            )
            .is_err());
        assert_eq!(col, [true; 5]);
        assert_eq!(InfoKeys::all().names(), StepInfo::names().as_slice());
    }
}
