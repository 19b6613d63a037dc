//! The CSV tables: what a run writes (`metrics.csv`, `poses.csv`) and what a batch
//! writes and reads back (`sweep.csv`, `means.csv`, `study.csv`).
//!
//! A table is one row type deriving `Serialize` and `Deserialize`: its header is the
//! struct's field names in order ([`columns`]), written by [`write()`] and read back by
//! header name by [`read`], never by position. Numbers keep the formatting the files have
//! always had: a float is written as Rust's `Display` prints it ([`display`]), not as the
//! `csv` crate would (`1.0` for `1`), and a measurement rounded to a fixed number of
//! decimals says so on its field ([`fixed`]).
//!
//! A run's `metrics.csv` is read here too, the columns a batch needs of it
//! ([`read_progress`], [`read_contacts`]).

use anyhow::{Context, Result};
use serde::de::{self, DeserializeOwned, Visitor};
use serde::{Deserialize, Serialize, Serializer};
use std::path::Path;

/// The header of row type `T`: its field names as serde sees them (renames included).
pub fn columns<T: DeserializeOwned>() -> &'static [&'static str] {
    let mut probe = Fields(&[]);
    let _ = T::deserialize(&mut probe);
    probe.0
}

/// Records the field list serde hands a struct's deserializer, then stops.
struct Fields(&'static [&'static str]);

impl<'de> de::Deserializer<'de> for &mut Fields {
    type Error = de::value::Error;

    fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, Self::Error> {
        Err(de::Error::custom("a table row is a struct"))
    }

    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _: &'static str,
        fields: &'static [&'static str],
        _: V,
    ) -> Result<V::Value, Self::Error> {
        self.0 = fields;
        Err(de::Error::custom("fields recorded"))
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes
        byte_buf option unit unit_struct newtype_struct seq tuple tuple_struct map enum
        identifier ignored_any
    }
}

/// A writer of rows of `T` that writes the header of `T` first, rows or no rows (the
/// `csv` crate would write a header only with the first row).
pub fn writer<T: DeserializeOwned, W: std::io::Write>(to: W) -> csv::Result<csv::Writer<W>> {
    let mut w = csv::WriterBuilder::new().has_headers(false).from_writer(to);
    w.write_record(columns::<T>())?;
    Ok(w)
}

/// Writes `rows` as `dir/name` under the header of `T`, also when there are no rows
/// (atomically: a hidden file, then a rename).
pub fn write<T: Serialize + DeserializeOwned>(dir: &Path, name: &str, rows: &[T]) -> Result<()> {
    let tmp = dir.join(format!(".{name}.tmp"));
    let what = || format!("writing {name}");
    {
        let file = std::fs::File::create(&tmp).with_context(what)?;
        let mut w = writer::<T, _>(file).with_context(what)?;
        for r in rows {
            w.serialize(r).with_context(what)?;
        }
        w.flush().with_context(what)?;
    }
    std::fs::rename(&tmp, dir.join(name)).with_context(what)
}

/// The rows of the CSV file at `path`, each field found by its header; every column of
/// `T` must be there but those in `optional` (columns older files lack, which `T` fills
/// with its `#[serde(default)]`). An error names the file, the row and the column.
pub fn read<T: DeserializeOwned>(path: &Path, optional: &[&str]) -> Result<Vec<T>> {
    let mut r =
        csv::Reader::from_path(path).with_context(|| format!("reading {}", path.display()))?;
    let header = r
        .headers()
        .with_context(|| format!("reading {}", path.display()))?
        .clone();
    if let Some(name) = columns::<T>()
        .iter()
        .find(|c| !optional.contains(c) && !header.iter().any(|h| h == **c))
    {
        anyhow::bail!("{}: no column {name}", path.display());
    }
    let mut rows = Vec::new();
    let mut record = csv::StringRecord::new();
    loop {
        match r.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
        }
        let line = record.position().map_or(0, |p| p.line());
        let row = record
            .deserialize(Some(&header))
            .map_err(|e| match e.kind() {
                csv::ErrorKind::Deserialize { err, .. } => match err.field() {
                    Some(i) => anyhow::anyhow!(
                        "{} row {line}: {} = {:?} is not valid: {}",
                        path.display(),
                        header.get(i as usize).unwrap_or("?"),
                        record.get(i as usize).unwrap_or(""),
                        err.kind()
                    ),
                    None => anyhow::anyhow!("{} row {line}: {}", path.display(), err.kind()),
                },
                _ => anyhow::anyhow!("{} row {line}: {e}", path.display()),
            })?;
        rows.push(row);
    }
    Ok(rows)
}

/// A float as `Display` writes it (`1`, `0.25`), the way the tables always have.
pub mod display {
    use serde::Serializer;

    /// Serializes `v` through `Display`.
    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(v)
    }
}

/// An optional float as `Display` writes it; `None` is an empty field.
pub mod display_opt {
    use serde::Serializer;

    /// Serializes `v` through `Display`, `None` as an empty field.
    pub fn serialize<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        match v {
            Some(v) => s.collect_str(v),
            None => s.serialize_none(),
        }
    }
}

/// A float rounded to `D` decimals (`{:.D}`): for measurements whose last digits are noise.
pub fn fixed<const D: usize, S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(&format_args!("{v:.prec$}", prec = D))
}

/// An optional float rounded to `D` decimals; `None` is an empty field.
pub fn fixed_opt<const D: usize, S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
    match v {
        Some(v) => fixed::<D, S>(v, s),
        None => s.serialize_none(),
    }
}

/// What a batch reads of one tick of a run's `metrics.csv` (the file has more columns).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
pub struct Progress {
    /// The tick.
    pub tick: u64,
    /// Connected robots.
    pub connected: u32,
    /// Sub-swarms.
    pub subswarms: u32,
    /// Centroid displacement from the start.
    pub distance: f64,
}

/// Every tick of a run's `metrics.csv`, as [`Progress`].
pub fn read_progress(path: &Path) -> Result<Vec<Progress>> {
    read(path, &[])
}

/// The near contacts and closest distance of one tick of `metrics.csv`.
#[derive(Clone, Copy, Debug, Deserialize)]
struct Contacts {
    near_contacts: u64,
    min_distance: Option<f64>,
}

/// The near contacts summed over every row of a run's `metrics.csv` and the smallest
/// `min_distance` of any row (`None` when no row has one).
pub fn read_contacts(path: &Path) -> Result<(u64, Option<f64>)> {
    let rows: Vec<Contacts> = read(path, &[])?;
    let sum = rows.iter().map(|r| r.near_contacts).sum();
    let least = rows
        .iter()
        .filter_map(|r| r.min_distance)
        .fold(None::<f64>, |l, d| Some(l.map_or(d, |l| l.min(d))));
    Ok((sum, least))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Default, PartialEq, Serialize, Deserialize)]
    struct T {
        name: String,
        #[serde(rename = "n")]
        count: u32,
        #[serde(serialize_with = "display::serialize")]
        x: f64,
        #[serde(serialize_with = "fixed::<3, _>")]
        wall: f64,
        #[serde(default, serialize_with = "display_opt::serialize")]
        least: Option<f64>,
        #[serde(default)]
        at: Option<u64>,
    }

    fn scratch(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("table-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn the_header_is_the_field_list_with_its_renames() {
        assert_eq!(columns::<T>(), ["name", "n", "x", "wall", "least", "at"]);
    }

    #[test]
    fn floats_are_written_as_display_prints_them_and_read_back_by_header() {
        let d = scratch("floats");
        let rows = [
            T {
                name: "a,b".into(),
                count: 3,
                x: 1.0,
                wall: 0.12345,
                least: Some(2.5),
                at: None,
            },
            T {
                name: "c".into(),
                x: 0.1 + 0.2,
                at: Some(7),
                ..T::default()
            },
        ];
        write(&d, "t.csv", &rows).unwrap();
        let text = std::fs::read_to_string(d.join("t.csv")).unwrap();
        assert_eq!(
            text,
            "name,n,x,wall,least,at\n\"a,b\",3,1,0.123,2.5,\nc,0,0.30000000000000004,0.000,,7\n"
        );
        let back: Vec<T> = read(&d.join("t.csv"), &[]).unwrap();
        assert_eq!(back[1], rows[1]);
        assert_eq!((back[0].wall, back[0].least), (0.123, Some(2.5)));
        write::<T>(&d, "empty.csv", &[]).unwrap();
        let text = std::fs::read_to_string(d.join("empty.csv")).unwrap();
        assert_eq!(text, "name,n,x,wall,least,at\n");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_bad_field_or_a_missing_column_is_named_with_its_file_and_row() {
        let d = scratch("bad");
        let p = d.join("t.csv");
        std::fs::write(&p, "name,n,x,wall,least,at\na,1,2,3,,\nb,-1,2,3,,\n").unwrap();
        let e = format!("{:#}", read::<T>(&p, &[]).unwrap_err());
        assert!(e.contains("t.csv row 3: n = \"-1\""), "{e}");
        std::fs::write(&p, "name,x,wall\na,2,3\n").unwrap();
        let e = format!("{:#}", read::<T>(&p, &[]).unwrap_err());
        assert!(e.ends_with("t.csv: no column n"), "{e}");
        // An older file without the optional columns reads, with their defaults.
        std::fs::write(&p, "wall,x,n,name\n3,2,1,a\n").unwrap();
        let back: Vec<T> = read(&p, &["least", "at"]).unwrap();
        assert_eq!((back[0].count, back[0].least), (1, None));
        let _ = std::fs::remove_dir_all(&d);
    }
}
