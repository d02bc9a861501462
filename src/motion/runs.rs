//! Per-frame boolean tracks (contacts, reach phases): closing short gaps and dropping short runs,
//! shared by the real-capture labeller and the locomotion synthesizer.

/// Sets to true every run of false frames of at most `max_gap` frames that has true frames on both
/// sides.
pub fn close_gaps(flags: &mut [bool], max_gap: usize) {
    let n = flags.len();
    let mut f = 0;
    while f < n {
        if flags[f] {
            f += 1;
            continue;
        }
        let start = f;
        while f < n && !flags[f] {
            f += 1;
        }
        if start > 0 && f < n && f - start <= max_gap {
            flags[start..f].iter_mut().for_each(|x| *x = true);
        }
    }
}

/// Sets to false every run of true frames shorter than `min_run`.
pub fn drop_short_runs(flags: &mut [bool], min_run: usize) {
    let n = flags.len();
    let mut f = 0;
    while f < n {
        if !flags[f] {
            f += 1;
            continue;
        }
        let start = f;
        while f < n && flags[f] {
            f += 1;
        }
        if f - start < min_run {
            flags[start..f].iter_mut().for_each(|x| *x = false);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_and_short_runs() {
        let mut f = vec![true, false, false, true, true, false, true, false, false, false, false];
        close_gaps(&mut f, 2);
        assert_eq!(f, [true, true, true, true, true, true, true, false, false, false, false]);
        drop_short_runs(&mut f, 8);
        assert!(f.iter().all(|x| !x));
    }
}
