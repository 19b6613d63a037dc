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
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        parse_list(s).map(NumList)
    }
}

/// Parses a [`NumList`].
pub fn parse_list(s: &str) -> Result<Vec<u32>, String> {
    let hint = "a comma-separated list of numbers or ranges, e.g. 1,2,5 or 1-15";
    let num = |t: &str| {
        t.trim()
            .parse::<u32>()
            .map_err(|_| format!("{:?} is not a whole number ≥ 0 (expected {hint})", t.trim()))
    };
    let mut out = Vec::new();
    let mut seen = HashSet::new();
    for item in s.split(',') {
        let item = item.trim();
        if item.is_empty() {
            return Err(format!("{s:?} has an empty item (expected {hint})"));
        }
        let (a, b) = match item.split_once('-') {
            Some((a, b)) => (num(a)?, num(b)?),
            None => {
                let v = num(item)?;
                (v, v)
            }
        };
        if a > b {
            return Err(format!("range {item:?} runs backwards (write {b}-{a})"));
        }
        if (b - a) as usize >= MAX_LIST || out.len() + (b - a) as usize >= MAX_LIST {
            return Err(format!("{s:?} has more than {MAX_LIST} values"));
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
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let mut out = Vec::new();
        for item in s.split(',') {
            let a: Algorithm = item
                .trim()
                .parse()
                .map_err(|e| format!("{:?} is not an algorithm: {e}", item.trim()))?;
            if a.python().is_some() {
                return Err(format!(
                    "{:?}: a sweep takes built-in algorithms; run a Python controller with `supervisor run`",
                    item.trim()
                ));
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
        assert!(parse_list("5-2").unwrap_err().contains("backwards"));
        let a: AlgorithmList = "alpha,improved,alpha-grid".parse().unwrap();
        assert_eq!(a.0, vec![Algorithm::Alpha, Algorithm::Improved]);
        assert!("alpha,gamma"
            .parse::<AlgorithmList>()
            .unwrap_err()
            .contains("gamma"));
    }
}
