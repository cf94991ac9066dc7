//! Markdown tables and number formatting for reports.

/// Renders a GitHub-flavoured Markdown table with padded columns.
pub fn markdown(headers: &[&str], rows: &[Vec<String>]) -> String {
    let cols = headers.len();
    let mut widths: Vec<usize> = headers.iter().map(|h| h.chars().count().max(3)).collect();
    for row in rows {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(cell.chars().count());
        }
    }
    let line = |cells: &mut dyn Iterator<Item = &str>| {
        let mut s = String::from("|");
        for w in &widths {
            let cell = cells.next().unwrap_or("");
            s.push(' ');
            s.push_str(cell);
            s.push_str(&" ".repeat(w - cell.chars().count()));
            s.push_str(" |");
        }
        s.push('\n');
        s
    };
    let mut out = line(&mut headers.iter().copied());
    out.push('|');
    for w in &widths {
        out.push_str(&"-".repeat(w + 2));
        out.push('|');
    }
    out.push('\n');
    for row in rows {
        debug_assert!(row.len() <= cols);
        out.push_str(&line(&mut row.iter().map(String::as_str)));
    }
    out
}

/// Formats a number for a table: integers as integers, otherwise a precision
/// that suits the magnitude.
pub fn num(v: f64) -> String {
    if !v.is_finite() {
        return format!("{v}");
    }
    if v.fract() == 0.0 && v.abs() < 1e15 {
        return format!("{v:.0}");
    }
    if v.abs() >= 100.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.3}")
    }
}

/// Fixed decimals, or `n/a` when missing.
pub fn fixed(v: Option<f64>, decimals: usize) -> String {
    match v {
        Some(v) => format!("{v:.decimals$}"),
        None => "n/a".to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pads_columns() {
        let t = markdown(
            &["a", "long header"],
            &[vec!["wide cell".into(), "1".into()]],
        );
        assert_eq!(
            t,
            "| a         | long header |\n\
             |-----------|-------------|\n\
             | wide cell | 1           |\n"
        );
    }

    #[test]
    fn formats_numbers() {
        assert_eq!(num(2.0), "2");
        assert_eq!(num(1234.567), "1234.6");
        assert_eq!(num(0.123456), "0.123");
        assert_eq!(fixed(Some(-150.26), 1), "-150.3");
        assert_eq!(fixed(None, 1), "n/a");
    }
}
