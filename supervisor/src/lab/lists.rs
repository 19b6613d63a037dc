//! The list values of a sweep's flags: numbers and ranges (`--sizes 8,20`,
//! `--alphas 1-15`) and algorithm names (`--algorithms alpha,improved`).

use shared::scenario::Algorithm;
use std::collections::HashSet;
use std::str::FromStr;

/// The longest list `--sizes`, `--alphas` or `--betas` may expand to.
pub const MAX_LIST: usize = 10_000;

/// A comma-separated list of numbers and inclusive ranges, e.g. `1,2,5` or `1-15` or
/// `1-3,8`: in the order given, duplicates dropped.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NumList(pub Vec<u32>);

impl FromStr for NumList {
    type Err = ListError;
    fn from_str(s: &str) -> Result<Self, ListError> {
        parse_list(s).map(NumList)
    }
}

const HINT: &str = "a comma-separated list of numbers or ranges, e.g. 1,2,5 or 1-15";

/// Why a list flag's value is refused; each names the item or list at fault.
#[derive(Debug, thiserror::Error)]
pub enum ListError {
    /// An item that is not a `u32`.
    #[error("{item:?} is not a whole number ≥ 0 (expected {HINT})")]
    NotWhole {
        /// The item, trimmed.
        item: String,
    },
    /// Two commas with nothing between, or an empty list.
    #[error("{list:?} has an empty item (expected {HINT})")]
    EmptyItem {
        /// The whole list.
        list: String,
    },
    /// `A-B` with `A > B`.
    #[error("range {item:?} runs backwards (write {to}-{from})")]
    Backwards {
        /// The range as given.
        item: String,
        /// Its first number.
        from: u32,
        /// Its last number.
        to: u32,
    },
    /// More than [`MAX_LIST`] values.
    #[error("{list:?} has more than {MAX_LIST} values")]
    TooLong {
        /// The whole list.
        list: String,
    },
    /// An item that is not an algorithm's name.
    #[error("{item:?} is not an algorithm: {why}")]
    NotAlgorithm {
        /// The item, trimmed.
        item: String,
        /// What [`Algorithm`]'s parser said.
        why: String,
    },
    /// A Python controller, which only `supervisor run` runs.
    #[error("{item:?}: a sweep takes built-in algorithms; run a Python controller with `supervisor run`")]
    Python {
        /// The item, trimmed.
        item: String,
    },
}

/// Parses a [`NumList`].
pub fn parse_list(s: &str) -> Result<Vec<u32>, ListError> {
    let num = |t: &str| {
        t.trim().parse::<u32>().map_err(|_| ListError::NotWhole {
            item: t.trim().into(),
        })
    };
    let mut out = Vec::new();
    let mut seen = HashSet::new();
    for item in s.split(',') {
        let item = item.trim();
        if item.is_empty() {
            return Err(ListError::EmptyItem { list: s.into() });
        }
        let (a, b) = match item.split_once('-') {
            Some((a, b)) => (num(a)?, num(b)?),
            None => {
                let v = num(item)?;
                (v, v)
            }
        };
        if a > b {
            return Err(ListError::Backwards {
                item: item.into(),
                from: a,
                to: b,
            });
        }
        if (b - a) as usize >= MAX_LIST || out.len() + (b - a) as usize >= MAX_LIST {
            return Err(ListError::TooLong { list: s.into() });
        }
        for v in a..=b {
            if seen.insert(v) {
                out.push(v);
            }
        }
    }
    Ok(out)
}

/// A comma-separated list of algorithm names, duplicates dropped.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AlgorithmList(pub Vec<Algorithm>);

impl FromStr for AlgorithmList {
    type Err = ListError;
    fn from_str(s: &str) -> Result<Self, ListError> {
        let mut out = Vec::new();
        for item in s.split(',').map(str::trim) {
            let a: Algorithm = item.parse().map_err(|why| ListError::NotAlgorithm {
                item: item.into(),
                why,
            })?;
            if a.python().is_some() {
                return Err(ListError::Python { item: item.into() });
            }
            if !out.contains(&a) {
                out.push(a);
            }
        }
        Ok(Self(out))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_take_numbers_and_ranges_in_order_without_duplicates() {
        assert_eq!(parse_list("1,2,5").unwrap(), vec![1, 2, 5]);
        assert_eq!(parse_list("1-4").unwrap(), vec![1, 2, 3, 4]);
        assert_eq!(parse_list(" 8 , 20 ").unwrap(), vec![8, 20]);
        assert_eq!(
            parse_list("10-12,1,11,3-3").unwrap(),
            vec![10, 11, 12, 1, 3]
        );
        assert_eq!(parse_list("7").unwrap(), vec![7]);
        for bad in [
            "", "1,,2", "a", "1-", "-3", "5-2", "1.5", "1-2-3", "0-100000",
        ] {
            assert!(parse_list(bad).is_err(), "{bad:?} should be rejected");
        }
        assert_eq!(
            parse_list("5-2").unwrap_err().to_string(),
            "range \"5-2\" runs backwards (write 2-5)"
        );
        let a: AlgorithmList = "alpha,improved,alpha-grid".parse().unwrap();
        assert_eq!(a.0, vec![Algorithm::Alpha, Algorithm::Improved]);
        assert!(matches!(
            "alpha,gamma".parse::<AlgorithmList>(),
            Err(ListError::NotAlgorithm { item, .. }) if item == "gamma"
        ));
    }
}
