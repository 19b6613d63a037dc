//! A run's CSV file (`metrics.csv`, `events.csv`) as JSON, one bounded page at a time.
//!
//! A page is at most [`MAX_ROWS`] rows and [`PAGE_BYTES`] bytes of the file, read with
//! `pread` from a cursor (the byte offset of a row, which the previous page gave as
//! `next`), so no request reads more than that however large the file, and a page of a
//! file still being written ends before its torn last row. The file must look like a
//! run's table: a header line of at most [`MAX_HEADER`] bytes whose first column is
//! `tick`.

use super::refusal::{refuse, Refusal};
use serde_json::{json, Value};
use std::fs::File;
use std::os::unix::fs::FileExt;

/// Rows per page at most (and by default).
pub const MAX_ROWS: usize = 5000;
/// Bytes of the file one page reads at most.
pub const PAGE_BYTES: usize = 1 << 20;
/// The header line's length at most, bytes.
pub const MAX_HEADER: usize = 64 << 10;

/// Up to `n` bytes of `file` from `at` (fewer at its end).
fn read_at_most(file: &File, at: u64, n: usize) -> std::io::Result<Vec<u8>> {
    let mut buf = vec![0; n];
    let mut got = 0;
    while got < n {
        match file.read_at(&mut buf[got..], at + got as u64) {
            Ok(0) => break,
            Ok(k) => got += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    buf.truncate(got);
    Ok(buf)
}

/// A cell as JSON: a whole number, else a finite number, else the text.
fn cell(c: &str) -> Value {
    if let Ok(i) = c.parse::<i64>() {
        return Value::from(i);
    }
    if let Ok(u) = c.parse::<u64>() {
        return Value::from(u);
    }
    c.parse::<f64>()
        .ok()
        .and_then(serde_json::Number::from_f64)
        .map_or_else(|| Value::String(c.to_string()), Value::Number)
}

fn io(name: &str) -> impl Fn(std::io::Error) -> Refusal + '_ {
    move |e| refuse(500, format!("reading {name}: {e}"))
}

/// The page of `file` (called `name` in messages) from `cursor` (the first row when
/// `None`): `{columns, rows, next, more}`; `next` is the cursor of the row after the
/// page, `more` whether rows after it are written already.
pub fn page(file: &File, name: &str, cursor: Option<u64>, limit: usize) -> Result<Value, Refusal> {
    if limit == 0 || limit > MAX_ROWS {
        return Err(refuse(400, format!("limit is 1..={MAX_ROWS} rows")));
    }
    let head = read_at_most(file, 0, MAX_HEADER).map_err(io(name))?;
    let Some(end) = head.iter().position(|&b| b == b'\n') else {
        if head.len() == MAX_HEADER {
            return Err(refuse(
                422,
                format!(
                    "{name}: no header line in its first {MAX_HEADER} bytes: not a run's table"
                ),
            ));
        }
        // The header is not written yet.
        return Ok(json!({"columns": [], "rows": [], "next": 0, "more": false}));
    };
    let columns: Vec<String> = csv::ReaderBuilder::new()
        .has_headers(false)
        .from_reader(&head[..end])
        .records()
        .next()
        .and_then(Result::ok)
        .map(|r| r.iter().map(str::to_string).collect())
        .unwrap_or_default();
    if columns.first().map(String::as_str) != Some("tick") {
        return Err(refuse(
            422,
            format!(
                "{name}: not a run's table (its first column is {:?}, not \"tick\")",
                columns.first().map_or("", String::as_str)
            ),
        ));
    }
    let body = end as u64 + 1;
    let start = cursor.unwrap_or(body);
    if start < body {
        return Err(refuse(400, format!("cursor {start} is inside the header")));
    }
    if start > body {
        let before = read_at_most(file, start - 1, 1).map_err(io(name))?;
        if before != b"\n" {
            return Err(refuse(
                400,
                format!("cursor {start} is not the start of a row of {name}"),
            ));
        }
    }
    let chunk = read_at_most(file, start, PAGE_BYTES).map_err(io(name))?;
    // Only whole lines: the last one may be being written.
    let whole = chunk.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    if whole == 0 && chunk.len() == PAGE_BYTES {
        return Err(refuse(
            422,
            format!(
                "{name}: a row of more than {PAGE_BYTES} bytes at byte {start}: not a run's table"
            ),
        ));
    }
    let mut r = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(&chunk[..whole]);
    let mut rows = Vec::new();
    let mut used = 0u64;
    let mut rec = csv::StringRecord::new();
    while rows.len() < limit {
        let at = start + used;
        match r.read_record(&mut rec) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => return Err(refuse(422, format!("{name}: row at byte {at}: {e}"))),
        }
        if rec.len() != columns.len() {
            return Err(refuse(
                422,
                format!(
                    "{name}: the row at byte {at} has {} cells, the header {}",
                    rec.len(),
                    columns.len()
                ),
            ));
        }
        rows.push(Value::Array(rec.iter().map(cell).collect()));
        used = r.position().byte();
    }
    let next = start + used;
    let more = (used as usize) < whole || chunk.len() == PAGE_BYTES;
    Ok(json!({"columns": columns, "rows": rows, "next": next, "more": more}))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file_with(name: &str, text: &[u8]) -> (std::path::PathBuf, File) {
        let p = std::env::temp_dir().join(format!("table-{name}-{}", std::process::id()));
        std::fs::write(&p, text).unwrap();
        let f = File::open(&p).unwrap();
        (p, f)
    }

    #[test]
    fn pages_follow_each_other_to_the_last_whole_row_and_numbers_stay_whole() {
        let (p, f) = file_with("pages", b"tick,x,kind\n0,1.5,kill\n1,250,a\n2,-3,b\n3,4");
        let a = page(&f, "t.csv", None, 2).unwrap();
        assert_eq!(a["rows"], json!([[0, 1.5, "kill"], [1, 250, "a"]]));
        assert_eq!(a["more"], true);
        let b = page(&f, "t.csv", a["next"].as_u64(), 2).unwrap();
        assert_eq!(
            b["rows"],
            json!([[2, -3, "b"]]),
            "the torn row 3 is left out"
        );
        assert_eq!(b["more"], false);
        let c = page(&f, "t.csv", b["next"].as_u64(), 2).unwrap();
        assert_eq!(c["rows"], json!([]));
        assert_eq!(c["next"], b["next"]);
        for (cursor, status) in [(3, 400), (13, 400), (5, 400)] {
            assert_eq!(
                page(&f, "t.csv", Some(cursor), 2).unwrap_err().status,
                status,
                "{cursor}"
            );
        }
        assert_eq!(page(&f, "t.csv", None, 0).unwrap_err().status, 400);
        assert_eq!(
            page(&f, "t.csv", None, MAX_ROWS + 1).unwrap_err().status,
            400
        );
        let _ = std::fs::remove_file(p);
    }

    #[test]
    fn a_file_that_is_not_a_run_table_is_refused_after_a_bounded_read() {
        let (p, f) = file_with("shadow", b"root:*:20228:0:99999:7:::\ndaemon:*:1\n");
        let e = page(&f, "metrics.csv", None, 10).unwrap_err();
        assert_eq!(e.status, 422);
        assert!(!e.message.contains("daemon"), "{}", e.message);
        // A header with no end (a sparse file's zeros) costs MAX_HEADER bytes.
        let (q, g) = file_with("zeros", &vec![0u8; MAX_HEADER + 10]);
        assert_eq!(page(&g, "metrics.csv", None, 10).unwrap_err().status, 422);
        let mut long = b"tick,x\n".to_vec();
        long.extend(vec![b'1'; PAGE_BYTES + 1]);
        let (r, h) = file_with("long", &long);
        assert_eq!(page(&h, "metrics.csv", None, 10).unwrap_err().status, 422);
        let (s, k) = file_with("ragged", b"tick,x\n1,2,3\n");
        assert_eq!(page(&k, "metrics.csv", None, 10).unwrap_err().status, 422);
        for x in [p, q, r, s] {
            let _ = std::fs::remove_file(x);
        }
    }
}
