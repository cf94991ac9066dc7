//! Shrinks a failing input while it still fails: removes ever smaller ranges (delta
//! debugging), then tries zeroing single bytes, so the saved regression input is short.

/// The smallest input found within `budget` tries for which `fails` still holds.
pub(crate) fn minimize(
    input: &[u8],
    budget: usize,
    mut fails: impl FnMut(&[u8]) -> bool,
) -> Vec<u8> {
    let mut best = input.to_vec();
    let mut tries = 0;
    let mut chunk = best.len().div_ceil(2).max(1);
    while chunk >= 1 && tries < budget {
        let mut at = 0;
        let mut shrunk = false;
        while at < best.len() && tries < budget {
            let end = (at + chunk).min(best.len());
            let mut candidate = best[..at].to_vec();
            candidate.extend_from_slice(&best[end..]);
            tries += 1;
            if fails(&candidate) {
                best = candidate;
                shrunk = true;
            } else {
                at += chunk;
            }
        }
        if !shrunk {
            if chunk == 1 {
                break;
            }
            chunk = chunk.div_ceil(2);
        }
    }
    for i in 0..best.len() {
        if tries >= budget {
            break;
        }
        if best[i] != 0 {
            let mut candidate = best.clone();
            candidate[i] = 0;
            tries += 1;
            if fails(&candidate) {
                best = candidate;
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shrinks_to_the_cause() {
        let input: Vec<u8> = (0..200u8).collect();
        let out = minimize(&input, 10_000, |c| c.contains(&77) && c.contains(&150));
        assert_eq!(out, vec![77, 150]);
    }
}
