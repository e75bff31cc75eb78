//! `avatar bench`: the figures the README quotes, measured on simulated rooms and the fixture
//! data. Benchmarks, not tests: they print medians and ratios from one run and assert nothing.

pub mod audio;
pub mod base;
pub mod eval;
pub mod hearing;
pub mod loudspeaker;
pub mod pipeline;
pub mod remote;
pub mod vision;

/// The median of `x` (the upper of the two middle values when their count is even).
pub(crate) fn median(x: &mut [f64]) -> f64 {
    x.sort_by(f64::total_cmp);
    x[x.len() / 2]
}

/// `text` (a markdown document) with the section of bench `name` replaced by `report`: the
/// lines between `<!-- avatar bench NAME -->` and `<!-- /avatar bench NAME -->`, appended at
/// the end when the document has none. Prose outside the markers is kept as it is.
pub fn replace_section(text: &str, name: &str, measured: &str, report: &str) -> String {
    let open = format!("<!-- avatar bench {name} -->");
    let close = format!("<!-- /avatar bench {name} -->");
    let section = format!(
        "{open}\n`avatar bench {name}`, {measured}:\n\n```text\n{}\n```\n{close}",
        report.trim_end()
    );
    match (text.find(&open), text.find(&close)) {
        (Some(a), Some(b)) if b > a => {
            format!("{}{section}{}", &text[..a], &text[b + close.len()..])
        }
        _ if text.trim().is_empty() => format!("{section}\n"),
        _ => format!("{}\n\n{section}\n", text.trim_end()),
    }
}

#[cfg(test)]
mod tests {
    use super::replace_section;

    #[test]
    fn a_bench_section_is_replaced_in_place_and_the_prose_around_it_kept() {
        let doc = "# Figures\n\nintro\n\n<!-- avatar bench base -->\nold\n<!-- /avatar bench base -->\n\nafter\n";
        let new = replace_section(doc, "base", "today", "turn 5: 0.32 s\n");
        assert_eq!(
            new,
            "# Figures\n\nintro\n\n<!-- avatar bench base -->\n`avatar bench base`, today:\n\n```text\nturn 5: 0.32 s\n```\n<!-- /avatar bench base -->\n\nafter\n"
        );
        assert_eq!(
            replace_section(&new, "base", "today", "turn 5: 0.32 s"),
            new
        );
    }

    #[test]
    fn a_bench_without_a_section_gets_one_at_the_end() {
        let new = replace_section("# Figures\n", "audio", "today", "x");
        assert!(new.starts_with("# Figures\n\n<!-- avatar bench audio -->"));
        assert!(new.ends_with("<!-- /avatar bench audio -->\n"));
    }
}
