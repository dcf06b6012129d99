//! [`Frame`]: a table read from Parquet, held as Arrow arrays.

use std::path::Path;

use arrow_array::cast::AsArray;
use arrow_array::types::{
    Float32Type, Float64Type, Int16Type, Int32Type, Int64Type, Int8Type, UInt16Type, UInt32Type, UInt64Type, UInt8Type,
};
use arrow_array::{Array, ArrayRef};
use arrow_schema::{DataType, TimeUnit};

use super::DataError;

/// A table read by [`read_table`](super::read_table): named columns in file
/// order, each one Arrow array holding every row of every file (the files'
/// record batches concatenated, shards in shard order). Dictionary columns
/// (pandas categoricals) hold their values; every other column keeps the
/// type it has in the file.
#[derive(Debug, Clone, Default)]
pub struct Frame {
    names: Vec<String>,
    columns: Vec<ArrayRef>,
    height: usize,
}

impl Frame {
    /// A frame of these columns, all of length `height`.
    pub(crate) fn new(names: Vec<String>, columns: Vec<ArrayRef>, height: usize) -> Self {
        debug_assert_eq!(names.len(), columns.len());
        debug_assert!(columns.iter().all(|c| c.len() == height));
        Self { names, columns, height }
    }

    /// Number of rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Number of columns.
    pub fn width(&self) -> usize {
        self.names.len()
    }

    /// Column names in table order.
    pub fn column_names(&self) -> Vec<&str> {
        self.names.iter().map(String::as_str).collect()
    }

    pub fn has_column(&self, name: &str) -> bool {
        self.names.iter().any(|n| n == name)
    }

    /// The column's values as one Arrow array.
    pub fn column(&self, name: &str) -> Option<&ArrayRef> {
        self.names.iter().position(|n| n == name).map(|i| &self.columns[i])
    }

    /// The column's Arrow type.
    pub fn dtype(&self, name: &str) -> Option<&DataType> {
        self.column(name).map(|c| c.data_type())
    }

    /// `(name, type)` of every column, in table order.
    pub fn schema(&self) -> impl Iterator<Item = (&str, &DataType)> {
        self.names.iter().map(String::as_str).zip(self.columns.iter().map(|c| c.data_type()))
    }

    /// Numeric or boolean column `name` as f64, rejecting nulls, NaN and
    /// infinities with the row that holds them. Errors name `path` (the file
    /// or directory the frame was read from), the column and the row.
    pub fn f64(&self, name: &str, path: &Path) -> Result<Vec<f64>, DataError> {
        let col = self.column(name).ok_or_else(|| DataError::MissingColumn {
            path: path.to_path_buf(),
            column: name.to_string(),
            available: self.names.join(", "),
        })?;
        let values = numbers(col.as_ref()).ok_or_else(|| DataError::WrongType {
            path: path.to_path_buf(),
            column: name.to_string(),
            dtype: type_name(col.data_type()),
            expected: "a numeric column".into(),
        })?;
        let bad = |row: usize, message: String| DataError::BadValue {
            path: path.to_path_buf(),
            column: name.to_string(),
            row,
            message,
        };
        values
            .into_iter()
            .enumerate()
            .map(|(row, v)| match v {
                Some(x) if x.is_finite() => Ok(x),
                Some(x) => Err(bad(row, format!("{x} is not a finite number"))),
                None => Err(bad(row, "missing value (null)".into())),
            })
            .collect()
    }

    /// A numeric or boolean column's values as f64 (`None` for a null; NaN
    /// and infinities kept), or `None` when the column is missing or not numeric.
    pub fn numbers(&self, name: &str) -> Option<Vec<Option<f64>>> {
        numbers(self.column(name)?.as_ref())
    }

    /// An integer column's values (every 8- to 64-bit signed or unsigned
    /// type fits in i128), or `None` when the column is missing or not integer.
    pub fn integers(&self, name: &str) -> Option<Vec<Option<i128>>> {
        let a = self.column(name)?;
        macro_rules! ints {
            ($t:ty) => {
                a.as_primitive::<$t>().iter().map(|v| v.map(i128::from)).collect()
            };
        }
        Some(match a.data_type() {
            DataType::Int8 => ints!(Int8Type),
            DataType::Int16 => ints!(Int16Type),
            DataType::Int32 => ints!(Int32Type),
            DataType::Int64 => ints!(Int64Type),
            DataType::UInt8 => ints!(UInt8Type),
            DataType::UInt16 => ints!(UInt16Type),
            DataType::UInt32 => ints!(UInt32Type),
            DataType::UInt64 => ints!(UInt64Type),
            _ => return None,
        })
    }

    /// A boolean column's values, or `None` when the column is missing or not boolean.
    pub fn bools(&self, name: &str) -> Option<Vec<Option<bool>>> {
        let a = self.column(name)?;
        matches!(a.data_type(), DataType::Boolean).then(|| a.as_boolean().iter().collect())
    }

    /// A string column's values (Utf8, LargeUtf8 or Utf8View; dictionary
    /// columns were decoded when read), or `None` when missing or not text.
    pub fn strs(&self, name: &str) -> Option<Vec<Option<&str>>> {
        let a = self.column(name)?;
        Some(match a.data_type() {
            DataType::Utf8 => a.as_string::<i32>().iter().collect(),
            DataType::LargeUtf8 => a.as_string::<i64>().iter().collect(),
            DataType::Utf8View => a.as_string_view().iter().collect(),
            _ => return None,
        })
    }

    /// Names of the numeric (or boolean) columns, in table order.
    pub fn numeric_columns(&self) -> Vec<String> {
        self.schema().filter(|(_, dt)| is_number(dt) || **dt == DataType::Boolean).map(|(n, _)| n.to_string()).collect()
    }
}

/// Values of a numeric or boolean array as f64, `None` for other types.
fn numbers(a: &dyn Array) -> Option<Vec<Option<f64>>> {
    macro_rules! prim {
        ($t:ty) => {
            a.as_primitive::<$t>().iter().map(|v| v.map(|x| x as f64)).collect()
        };
    }
    Some(match a.data_type() {
        DataType::Int8 => prim!(Int8Type),
        DataType::Int16 => prim!(Int16Type),
        DataType::Int32 => prim!(Int32Type),
        DataType::Int64 => prim!(Int64Type),
        DataType::UInt8 => prim!(UInt8Type),
        DataType::UInt16 => prim!(UInt16Type),
        DataType::UInt32 => prim!(UInt32Type),
        DataType::UInt64 => prim!(UInt64Type),
        DataType::Float32 => prim!(Float32Type),
        DataType::Float64 => prim!(Float64Type),
        DataType::Boolean => a.as_boolean().iter().map(|v| v.map(|b| if b { 1.0 } else { 0.0 })).collect(),
        _ => return None,
    })
}

/// 8- to 64-bit signed or unsigned integers.
pub fn is_integer(dt: &DataType) -> bool {
    use DataType as D;
    matches!(dt, D::Int8 | D::Int16 | D::Int32 | D::Int64 | D::UInt8 | D::UInt16 | D::UInt32 | D::UInt64)
}

/// 32- and 64-bit floats (16-bit floats are refused when a table is read).
pub fn is_float(dt: &DataType) -> bool {
    matches!(dt, DataType::Float32 | DataType::Float64)
}

/// Integers and floats (not booleans).
pub fn is_number(dt: &DataType) -> bool {
    is_integer(dt) || is_float(dt)
}

/// Text columns.
pub fn is_string(dt: &DataType) -> bool {
    matches!(dt, DataType::Utf8 | DataType::LargeUtf8 | DataType::Utf8View)
}

/// The short name error messages give a column type: `i8` … `u64`, `f32`,
/// `f64`, `bool`, `str`, `binary`, `date`, `datetime[μs]`, `list[f64]`, …
/// (the names polars and pandas users know); other types as Arrow names them.
pub fn type_name(dt: &DataType) -> String {
    use DataType as D;
    let unit = |u: &TimeUnit| match u {
        TimeUnit::Second => "s",
        TimeUnit::Millisecond => "ms",
        TimeUnit::Microsecond => "μs",
        TimeUnit::Nanosecond => "ns",
    };
    match dt {
        D::Null => "null".into(),
        D::Boolean => "bool".into(),
        D::Int8 => "i8".into(),
        D::Int16 => "i16".into(),
        D::Int32 => "i32".into(),
        D::Int64 => "i64".into(),
        D::UInt8 => "u8".into(),
        D::UInt16 => "u16".into(),
        D::UInt32 => "u32".into(),
        D::UInt64 => "u64".into(),
        D::Float16 => "f16".into(),
        D::Float32 => "f32".into(),
        D::Float64 => "f64".into(),
        D::Utf8 | D::LargeUtf8 | D::Utf8View => "str".into(),
        D::Binary | D::LargeBinary | D::BinaryView | D::FixedSizeBinary(_) => "binary".into(),
        D::Date32 | D::Date64 => "date".into(),
        D::Time32(_) | D::Time64(_) => "time".into(),
        D::Timestamp(u, None) => format!("datetime[{}]", unit(u)),
        D::Timestamp(u, Some(tz)) => format!("datetime[{}, {tz}]", unit(u)),
        D::Duration(u) => format!("duration[{}]", unit(u)),
        D::List(f) | D::LargeList(f) | D::ListView(f) | D::LargeListView(f) => {
            format!("list[{}]", type_name(f.data_type()))
        }
        D::Dictionary(_, v) => type_name(v),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow_array::{BooleanArray, Float32Array, StringArray, UInt64Array};
    use std::sync::Arc;

    fn frame() -> Frame {
        let cols: Vec<ArrayRef> = vec![
            Arc::new(UInt64Array::from(vec![Some(u64::MAX), None])),
            Arc::new(Float32Array::from(vec![Some(0.5), Some(f32::NAN)])),
            Arc::new(BooleanArray::from(vec![true, false])),
            Arc::new(StringArray::from(vec![Some("a"), None])),
        ];
        Frame::new(vec!["u".into(), "f".into(), "b".into(), "s".into()], cols, 2)
    }

    #[test]
    fn typed_accessors_keep_nulls_and_refuse_other_types() {
        let f = frame();
        assert_eq!((f.height(), f.width()), (2, 4));
        assert_eq!(f.column_names(), ["u", "f", "b", "s"]);
        assert_eq!(f.integers("u").unwrap(), [Some(u64::MAX as i128), None]);
        assert_eq!(f.integers("f"), None);
        let x = f.numbers("f").unwrap();
        assert_eq!(x[0], Some(0.5));
        assert!(x[1].unwrap().is_nan());
        assert_eq!(f.numbers("b").unwrap(), [Some(1.0), Some(0.0)]);
        assert_eq!(f.bools("b").unwrap(), [Some(true), Some(false)]);
        assert_eq!(f.strs("s").unwrap(), [Some("a"), None]);
        assert_eq!((f.strs("u"), f.bools("s"), f.numbers("s"), f.numbers("nope")), (None, None, None, None));
        assert_eq!(f.numeric_columns(), ["u", "f", "b"]);
    }

    #[test]
    fn type_names_are_short() {
        use arrow_schema::Field;
        assert_eq!(type_name(&DataType::Utf8), "str");
        assert_eq!(type_name(&DataType::LargeUtf8), "str");
        assert_eq!(type_name(&DataType::UInt64), "u64");
        assert_eq!(type_name(&DataType::Timestamp(TimeUnit::Microsecond, None)), "datetime[μs]");
        let list = DataType::List(Arc::new(Field::new("item", DataType::Int8, true)));
        assert_eq!(type_name(&list), "list[i8]");
        assert_eq!(type_name(&DataType::Decimal128(10, 2)), "Decimal128(10, 2)");
    }
}
