//! "did you mean" hints for misspelt names.

/// Levenshtein distance between two short strings.
pub fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            let sub = prev[j] + usize::from(ca != *cb);
            cur[j + 1] = sub.min(prev[j + 1] + 1).min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

/// `", did you mean `x`?"` for the closest candidate within a third of the length, else `""`.
pub fn did_you_mean<S: AsRef<str>>(word: &str, candidates: &[S]) -> String {
    let best = candidates.iter().map(|c| (edit_distance(word, c.as_ref()), c.as_ref())).min_by_key(|(d, _)| *d);
    match best {
        Some((d, c)) if d <= (word.len().max(3) / 3).max(1) + 1 && d < word.len().max(c.len()) => {
            format!(", did you mean `{c}`?")
        }
        _ => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn distance_and_hint() {
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(did_you_mean("gpc_trian", &["gpc_train", "split"]), ", did you mean `gpc_train`?");
        assert_eq!(did_you_mean("zzzzzz", &["gpc_train", "split"]), "");
    }
}
