//! Diagnostics of the `parse` and `check` phases, rendered in the style of
//! rustc and syn:
//!
//! ```text
//! error: unknown symbol `EIz`
//!   --> models/x.kane:12:27
//!    |
//! 12 |     strain_energy = 1/2 * EIz * d(u2, x, 2)^2;
//!    |                           ^^^ expected a constant, field, signal or let-binding (did you mean `EIzz`?)
//! ```
//!
//! Columns count characters (a tab counts as one); the caret line repeats the
//! tabs of the source line so that carets line up in a terminal.

use std::fmt;

use proc_macro2::Span;

/// A place in the source text: a 1-based line and 0-based character columns.
///
/// Converting a `proc_macro2::Span` ([`SourceSpan::from_span`],
/// [`Diagnostic::new`]) must happen on the thread that parsed the source:
/// proc-macro2 keeps span locations in a thread-local source map.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct SourceSpan {
    /// First line (1-based).
    pub line: usize,
    /// First column on `line` (0-based, in characters).
    pub col_start: usize,
    /// Last line (1-based); equal to `line` for one-line spans.
    pub end_line: usize,
    /// Column just past the end on `end_line` (0-based, in characters).
    pub col_end: usize,
}

impl SourceSpan {
    /// The location of a `proc_macro2` span, or `None` for a span that points
    /// nowhere (the call site, which syn uses for "end of input").
    #[must_use]
    pub fn from_span(span: Span) -> Option<SourceSpan> {
        let start = span.start();
        let end = span.end();
        if start.line == 0 || (start == end && start.line == 1 && start.column == 0) {
            // `Span::call_site()`: proc-macro2 maps it to 1:0, zero width.
            // Real tokens are never empty, so this is unambiguous except for
            // lexer errors at 1:0, which are built with `at_position`.
            return None;
        }
        Some(SourceSpan {
            line: start.line,
            col_start: start.column,
            end_line: end.line.max(start.line),
            col_end: end.column,
        })
    }

    /// A one-character span at a line and column.
    #[must_use]
    pub fn at_position(line: usize, col: usize) -> SourceSpan {
        SourceSpan {
            line,
            col_start: col,
            end_line: line,
            col_end: col + 1,
        }
    }

    /// A span just past the last character of `source` (for "unexpected end
    /// of input").
    #[must_use]
    pub fn end_of(source: &str) -> SourceSpan {
        let trimmed = source.trim_end();
        let line = trimmed.lines().count().max(1);
        let col = trimmed.lines().last().map_or(0, |l| l.chars().count());
        SourceSpan::at_position(line, col)
    }
}

/// One problem found in a model description.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Diagnostic {
    /// Headline: short, lower-case, naming the element
    /// (``unknown symbol `EIz` ``).
    pub message: String,
    /// Where the problem is (`None` when it has no place, e.g. an
    /// unreadable file).
    pub span: Option<SourceSpan>,
    /// Text printed after the carets: what was expected, what was found.
    pub label: String,
    /// An optional hint printed as `= help: ...`.
    pub help: Option<String>,
}

impl Diagnostic {
    /// A diagnostic pointing at `span`, with an empty label.
    #[must_use]
    pub fn new(message: impl Into<String>, span: Span) -> Diagnostic {
        Diagnostic {
            message: message.into(),
            span: SourceSpan::from_span(span),
            label: String::new(),
            help: None,
        }
    }

    /// A diagnostic pointing at an explicit location (or nowhere).
    #[must_use]
    pub fn at(message: impl Into<String>, span: Option<SourceSpan>) -> Diagnostic {
        Diagnostic {
            message: message.into(),
            span,
            label: String::new(),
            help: None,
        }
    }

    /// Sets the label printed after the carets.
    #[must_use]
    pub fn with_label(mut self, label: impl Into<String>) -> Diagnostic {
        self.label = label.into();
        self
    }

    /// Sets the help line.
    #[must_use]
    pub fn with_help(mut self, help: impl Into<String>) -> Diagnostic {
        self.help = Some(help.into());
        self
    }
}

/// All the problems found in one description, with the file name and source
/// needed to render them. Implements [`fmt::Display`] (the rendered report)
/// and [`std::error::Error`].
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Diagnostics {
    /// File name shown after `-->`.
    pub file: String,
    /// The source text the spans refer to (may be empty: then no source
    /// lines are shown, see [`Diagnostics::with_source`]).
    pub source: String,
    /// The problems, in the order found.
    pub diagnostics: Vec<Diagnostic>,
}

impl Diagnostics {
    /// An empty set of diagnostics for `file` with `source`.
    #[must_use]
    pub fn new(file: impl Into<String>, source: impl Into<String>) -> Diagnostics {
        Diagnostics {
            file: file.into(),
            source: source.into(),
            diagnostics: Vec::new(),
        }
    }

    /// Attaches the file name and source text (the `check` phase does not
    /// see the source, so its diagnostics come without it).
    #[must_use]
    pub fn with_source(
        mut self,
        file: impl Into<String>,
        source: impl Into<String>,
    ) -> Diagnostics {
        self.file = file.into();
        self.source = source.into();
        self
    }

    /// Adds a diagnostic.
    pub fn push(&mut self, diagnostic: Diagnostic) {
        self.diagnostics.push(diagnostic);
    }

    /// Whether there are no diagnostics.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.diagnostics.is_empty()
    }

    /// How many diagnostics there are.
    #[must_use]
    pub fn len(&self) -> usize {
        self.diagnostics.len()
    }

    /// The diagnostics, in order.
    pub fn iter(&self) -> std::slice::Iter<'_, Diagnostic> {
        self.diagnostics.iter()
    }

    /// The headlines only, one per diagnostic (handy in tests).
    #[must_use]
    pub fn messages(&self) -> Vec<String> {
        self.diagnostics.iter().map(|d| d.message.clone()).collect()
    }

    fn render_one(&self, d: &Diagnostic, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "error: {}", d.message)?;
        let Some(span) = d.span else {
            if !self.file.is_empty() {
                writeln!(f, " --> {}", self.file)?;
            }
            if !d.label.is_empty() {
                writeln!(f, "  = note: {}", d.label)?;
            }
            if let Some(help) = &d.help {
                writeln!(f, "  = help: {help}")?;
            }
            return Ok(());
        };
        let width = span.line.to_string().len();
        let pad = " ".repeat(width);
        let file = if self.file.is_empty() {
            "<description>"
        } else {
            &self.file
        };
        writeln!(f, "{pad}--> {file}:{}:{}", span.line, span.col_start + 1)?;
        let text = span
            .line
            .checked_sub(1)
            .and_then(|i| self.source.lines().nth(i));
        match text {
            Some(text) if !self.source.is_empty() => {
                writeln!(f, "{pad} |")?;
                writeln!(f, "{} | {}", span.line, text.trim_end())?;
                let chars: Vec<char> = text.chars().collect();
                let start = span.col_start.min(chars.len());
                let end = if span.end_line > span.line {
                    chars.len()
                } else {
                    span.col_end.min(chars.len())
                };
                let carets = end.saturating_sub(start).max(1);
                let lead: String = chars[..start]
                    .iter()
                    .map(|&c| if c == '\t' { '\t' } else { ' ' })
                    .collect();
                let label = if d.label.is_empty() {
                    String::new()
                } else {
                    format!(" {}", d.label)
                };
                writeln!(f, "{pad} | {lead}{}{label}", "^".repeat(carets))?;
            }
            _ => {
                if !d.label.is_empty() {
                    writeln!(f, "{pad} = note: {}", d.label)?;
                }
            }
        }
        if let Some(help) = &d.help {
            writeln!(f, "{pad} = help: {help}")?;
        }
        Ok(())
    }
}

impl fmt::Display for Diagnostics {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, d) in self.diagnostics.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            self.render_one(d, f)?;
        }
        Ok(())
    }
}

impl std::error::Error for Diagnostics {}

impl IntoIterator for Diagnostics {
    type Item = Diagnostic;
    type IntoIter = std::vec::IntoIter<Diagnostic>;

    fn into_iter(self) -> Self::IntoIter {
        self.diagnostics.into_iter()
    }
}

impl<'a> IntoIterator for &'a Diagnostics {
    type Item = &'a Diagnostic;
    type IntoIter = std::slice::Iter<'a, Diagnostic>;

    fn into_iter(self) -> Self::IntoIter {
        self.diagnostics.iter()
    }
}

/// Edit distance between two names, for "did you mean" suggestions.
#[must_use]
pub fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.chars().collect();
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    let mut cur = vec![0; b.len() + 1];
    for i in 1..=a.len() {
        cur[0] = i;
        for j in 1..=b.len() {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            cur[j] = (prev[j] + 1).min(cur[j - 1] + 1).min(prev[j - 1] + cost);
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[b.len()]
}

/// The candidate closest to `name`, if it is close enough to be a likely typo
/// (a case-only difference, or for names of three or more characters an
/// edit distance of at most a third of the length, and at least one).
#[must_use]
pub fn suggest<'a>(name: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    let len = name.chars().count();
    let limit = if len < 3 { 0 } else { (len / 3).max(1) };
    let mut best: Option<(usize, &'a str)> = None;
    for c in candidates {
        if c == name {
            continue;
        }
        let dist = if c.eq_ignore_ascii_case(name) {
            0
        } else {
            edit_distance(name, c)
        };
        if dist <= limit && best.is_none_or(|(d, b)| dist < d || (dist == d && c < b)) {
            best = Some((dist, c));
        }
    }
    best.map(|(_, c)| c)
}
