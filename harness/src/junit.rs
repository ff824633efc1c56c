//! Results where CI dashboards read them: a JUnit XML report (`--junit FILE` of `run` and
//! `campaign`), one test case per scenario variant × law, each assertion's verdict and figure
//! in its output, a failed one in its `<failure>`.
//!
//! The layout is the one Jenkins, GitLab and GitHub's JUnit consumers read (`testsuites` →
//! `testsuite` → `testcase`, `failure` with a `message`, `system-out`). It is a dozen kinds of
//! element written once, so it is written here with its escaping rather than through an XML
//! crate the workspace does not otherwise need.

use std::fmt::Write as _;
use std::path::Path;

/// One run as a test case.
#[derive(Debug, Clone, PartialEq)]
pub struct TestCase {
    /// The scenario file it came from (JUnit's class name: cases group by file).
    pub classname: String,
    /// `variant / law`.
    pub name: String,
    /// Wall-clock seconds the run took.
    pub time_s: f64,
    /// Every verdict, `name: value (limit) pass|FAIL`.
    pub verdicts: Vec<String>,
    /// The failed ones (empty: the case passed).
    pub failures: Vec<String>,
}

impl TestCase {
    /// The case of a run: `outcome`'s verdicts, `time_s` of wall clock.
    pub fn of(outcome: &crate::run::RunOutcome, time_s: f64) -> Self {
        let mut failures: Vec<String> = outcome.verdicts.iter().filter(|v| v.failed()).map(|v| v.describe()).collect();
        if !outcome.passed && failures.is_empty() {
            failures.push(if outcome.interrupted { "interrupted".into() } else { "the run did not pass".into() });
        }
        Self {
            classname: outcome.source.clone(),
            name: format!("{} / {}", outcome.scenario, outcome.law),
            time_s,
            verdicts: outcome.verdicts.iter().map(|v| v.describe()).collect(),
            failures,
        }
    }
}

/// `text` with XML's five special characters escaped, and control characters XML 1.0 cannot
/// hold replaced.
fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            '\n' | '\t' | '\r' => out.push(c),
            c if (c as u32) < 0x20 => out.push('\u{FFFD}'),
            c => out.push(c),
        }
    }
    out
}

/// The report of `cases` as one test suite named `suite`.
pub fn report(suite: &str, cases: &[TestCase]) -> String {
    let failures = cases.iter().filter(|c| !c.failures.is_empty()).count();
    let time_s: f64 = cases.iter().map(|c| c.time_s).sum();
    let mut xml = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        xml,
        "<testsuites name=\"cmor-hil\" tests=\"{}\" failures=\"{failures}\" errors=\"0\" time=\"{time_s:.3}\">",
        cases.len()
    );
    let _ = writeln!(
        xml,
        "  <testsuite name=\"{}\" tests=\"{}\" failures=\"{failures}\" errors=\"0\" skipped=\"0\" time=\"{time_s:.3}\">",
        escape(suite),
        cases.len()
    );
    for case in cases {
        let _ = writeln!(
            xml,
            "    <testcase classname=\"{}\" name=\"{}\" time=\"{:.3}\">",
            escape(&case.classname),
            escape(&case.name),
            case.time_s
        );
        if !case.failures.is_empty() {
            let _ = writeln!(
                xml,
                "      <failure message=\"{}\" type=\"assertion\">{}</failure>",
                escape(&case.failures.join("; ")),
                escape(&case.failures.join("\n"))
            );
        }
        let _ = writeln!(xml, "      <system-out>{}</system-out>", escape(&case.verdicts.join("\n")));
        xml.push_str("    </testcase>\n");
    }
    xml.push_str("  </testsuite>\n</testsuites>\n");
    xml
}

/// Writes the report to `path` whole (a reader never sees half of it).
pub fn write(path: &Path, suite: &str, cases: &[TestCase]) -> anyhow::Result<()> {
    crate::files::write_whole(path, report(suite, cases)).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_case_carries_its_failures_and_every_case_its_verdicts() {
        let cases = [
            TestCase {
                classname: "scenarios/a.toml".into(),
                name: "circle / shifted".into(),
                time_s: 1.5,
                verdicts: vec!["max_rmse_y_m: 0.001 (limit 0.002) pass".into()],
                failures: vec![],
            },
            TestCase {
                classname: "scenarios/b.toml".into(),
                name: "lines[heading_deg=45.0] / pid".into(),
                time_s: 0.25,
                verdicts: vec!["max_rmse_y_m: 0.003 (limit 0.002) FAIL".into()],
                failures: vec!["max_rmse_y_m: 0.003 (limit 0.002) FAIL".into()],
            },
        ];
        let xml = report("harness run", &cases);
        assert!(xml.contains("<testsuite name=\"harness run\" tests=\"2\" failures=\"1\""), "{xml}");
        assert!(xml.contains("<failure message=\"max_rmse_y_m: 0.003 (limit 0.002) FAIL\""), "{xml}");
        assert_eq!(xml.matches("<system-out>").count(), 2);
        assert!(xml.contains("time=\"1.750\""));
    }

    #[test]
    fn markup_in_names_is_escaped() {
        assert_eq!(escape("a<b & \"c\" 'd' >\u{1}"), "a&lt;b &amp; &quot;c&quot; &apos;d&apos; &gt;\u{FFFD}");
    }
}
