//! The `parse` phase: model description text to [`crate::ast::Model`].
//!
//! The text is tokenized by `proc_macro2` (so `//` and `/* */` comments are
//! dropped, and `///` doc comments are accepted between items) and parsed
//! with `syn`. Expressions have their own precedence-climbing parser, since
//! the description language's `^` is exponentiation, not Rust's xor.
//!
//! # Grammar
//!
//! ```text
//! file        := item*
//! item        := "model" NAME STRING? ";"            (first item)
//!              | "constants" NAME ("," NAME)* ","? ";"
//!              | "frame" NAME "{" frame_item* "}"
//!              | "body" NAME "on" NAME "in" expr ".." expr "{" body_item* "}"
//!              | "accurate_to" "order" INTEGER ";"
//!              | "rigid" NAME "in" NAME "{" rigid_item* "}"
//!              | "torque" NAME "about" NAME "on" NAME ";"
//! frame_item  := "basis" NAME "," NAME "," NAME ";"
//!              | "angular_velocity" NAME "=" "(" NAME "," NAME "," NAME ")" ";"
//!              | "base_velocity" NAME "=" "(" NAME "," NAME "," NAME ")" ";"
//!              | "free" NAME ("angle" | "position") NAME ";"
//! rigid_item  := "inertia" expr "about" NAME ";"
//!              | "inertia" "=" "(" expr ("," expr)* ")" ";"    (3 or 6)
//!              | "mass" expr ("at" expr)? ";"
//! body_item   := "density" "="? expr ";"
//!              | "field" NAME "=" FAMILY "(" (NAME | INTEGER) ")" ";"
//!              | "let" NAME "=" expr ";"
//!              | "displacement" NAME "=" expr ";"
//!              | "position" NAME "=" expr ";"
//!              | "velocity" ("=" expr | "auto") ";"
//!              | "strain_energy" "=" expr ";"
//!              | "dissipation" "=" expr ";"
//!              | "point_mass" expr "at" expr ";"
//!              | ("check" | "use") "partial_velocity" "(" NAME ")" "=" expr ";"
//!              | ("check" | "use") "acceleration" "=" expr ";"
//!              | "force" NAME "at" expr "along" NAME ";"
//! expr        := sum
//! sum         := product (("+" | "-") product)*
//! product     := unary (("*" | "/") unary)*
//! unary       := "-" unary | power
//! power       := primary ("^" unary)?     (right-assoc; the exponent must be
//!                                          a non-negative integer literal)
//! primary     := NUMBER | NAME | NAME "(" (expr ("," expr)* ","?)? ")"
//!              | "(" expr ")"
//! ```
//!
//! The divisor of `/` must be constant: a product, quotient or power of
//! constants and numbers (`x / L`, `EA / (2 * L)`); the checker refuses the
//! spatial variable, fields and signals there.
//!
//! Numbers are integer or decimal literals (`2`, `0.5`, `1e-3`), kept exact
//! as rationals. Errors are recovered at item boundaries (a `;` or a braced
//! item), so several syntax errors are reported at once.

use std::path::Path;
use std::str::FromStr;

use proc_macro2::{Delimiter, Span, TokenStream, TokenTree};
use syn::parse::discouraged::Speculative;
use syn::parse::{Parse, ParseStream, Parser};
use syn::{Ident, Token};

use crate::ast::{
    BinOp, Body, Expr, FieldDecl, Force, Frame, FreeDecl, HandMode, HandStated, HandTarget,
    Inertia, Let, ModeCount, Model, Name, PointMass, RigidBody, RigidMass, Torque, Velocity,
};
use crate::diagnostic::{Diagnostic, Diagnostics, SourceSpan};

/// Keywords of the description language.
mod kw {
    syn::custom_keyword!(model);
    syn::custom_keyword!(frame);
    syn::custom_keyword!(basis);
    syn::custom_keyword!(angular_velocity);
    syn::custom_keyword!(base_velocity);
    syn::custom_keyword!(constants);
    syn::custom_keyword!(body);
    syn::custom_keyword!(on);
    syn::custom_keyword!(density);
    syn::custom_keyword!(field);
    syn::custom_keyword!(displacement);
    syn::custom_keyword!(position);
    syn::custom_keyword!(velocity);
    syn::custom_keyword!(auto);
    syn::custom_keyword!(strain_energy);
    syn::custom_keyword!(dissipation);
    syn::custom_keyword!(point_mass);
    syn::custom_keyword!(at);
    syn::custom_keyword!(check);
    syn::custom_keyword!(partial_velocity);
    syn::custom_keyword!(acceleration);
    syn::custom_keyword!(accurate_to);
    syn::custom_keyword!(order);
    syn::custom_keyword!(free);
    syn::custom_keyword!(angle);
    syn::custom_keyword!(rigid);
    syn::custom_keyword!(inertia);
    syn::custom_keyword!(about);
    syn::custom_keyword!(mass);
    syn::custom_keyword!(torque);
    syn::custom_keyword!(force);
    syn::custom_keyword!(along);
}

/// Deepest nesting of parentheses, calls and unary minus the parser follows.
const MAX_NESTING: usize = 64;
/// Deepest nesting of delimiters handed to syn (whose token buffer recurses).
const MAX_DELIMITER_DEPTH: usize = 100;
/// Deepest expression tree accepted (keeps later recursive phases safe).
const MAX_TREE_DEPTH: usize = 400;

const TOP_KEYWORDS: &[&str] = &[
    "model",
    "constants",
    "frame",
    "body",
    "accurate_to",
    "rigid",
    "torque",
];
const FRAME_KEYWORDS: &[&str] = &["basis", "angular_velocity", "base_velocity", "free"];
const RIGID_KEYWORDS: &[&str] = &["inertia", "mass"];
const BODY_KEYWORDS: &[&str] = &[
    "density",
    "field",
    "let",
    "displacement",
    "position",
    "velocity",
    "strain_energy",
    "dissipation",
    "point_mass",
    "check",
    "use",
    "force",
];

/// Separates headline, label and help inside a `syn::Error` message.
const SEP: char = '\u{1f}';

/// Parses a model description.
///
/// `file` is the name shown in diagnostics.
///
/// # Errors
///
/// Every lexical and syntax error found (the parser recovers at item
/// boundaries), duplicated items, and missing `model`, `frame` or `body`.
pub fn parse_str(source: &str, file: &str) -> Result<Model, Diagnostics> {
    let mut diags = Diagnostics::new(file, source);
    let tokens = match TokenStream::from_str(source) {
        Ok(tokens) => tokens,
        Err(e) => {
            diags.push(lex_diagnostic(source, e.span()));
            return Err(diags);
        }
    };
    if let Some(span) = too_deep(&tokens) {
        diags.push(
            Diagnostic::new("delimiters nested too deeply", span).with_label(format!(
                "more than {MAX_DELIMITER_DEPTH} levels of `(`, `[` or `{{`"
            )),
        );
        return Err(diags);
    }
    let raw = match parse_raw.parse2(tokens) {
        Ok(raw) => raw,
        Err(e) => {
            // Not reached (`parse_raw` recovers), but never panic.
            push_syn(&mut diags, source, e);
            return Err(diags);
        }
    };
    let had_errors = !raw.errors.is_empty();
    for e in raw.errors {
        push_syn(&mut diags, source, e);
    }
    let model = assemble(raw.items, &raw.attempted, had_errors, source, &mut diags);
    match model {
        Some(model) if diags.is_empty() => Ok(model),
        _ => Err(diags),
    }
}

/// Reads and parses a model description file; returns the model and the
/// source text (for later diagnostics, see [`Diagnostics::with_source`]).
///
/// # Errors
///
/// An unreadable file (a diagnostic naming the path), or the errors of
/// [`parse_str`].
pub fn parse_file(path: &Path) -> Result<(Model, String), Diagnostics> {
    let file = path.display().to_string();
    let source = std::fs::read_to_string(path).map_err(|e| {
        let mut d = Diagnostics::new(file.clone(), String::new());
        d.push(Diagnostic::at(format!("cannot read `{file}`: {e}"), None));
        d
    })?;
    let model = parse_str(&source, &file)?;
    Ok((model, source))
}

/// The span of the first group nested deeper than [`MAX_DELIMITER_DEPTH`].
fn too_deep(tokens: &TokenStream) -> Option<Span> {
    let mut stack = vec![tokens.clone().into_iter()];
    while let Some(iter) = stack.last_mut() {
        match iter.next() {
            Some(TokenTree::Group(g)) => {
                if stack.len() > MAX_DELIMITER_DEPTH {
                    return Some(g.span_open());
                }
                stack.push(g.stream().into_iter());
            }
            Some(_) => {}
            None => {
                stack.pop();
            }
        }
    }
    None
}

// ---------------------------------------------------------------------------
// Errors

fn err(span: Span, message: impl Into<String>, label: impl Into<String>) -> syn::Error {
    syn::Error::new(span, format!("{}{SEP}{}", message.into(), label.into()))
}

fn err_help(
    span: Span,
    message: impl Into<String>,
    label: impl Into<String>,
    help: impl Into<String>,
) -> syn::Error {
    syn::Error::new(
        span,
        format!(
            "{}{SEP}{}{SEP}{}",
            message.into(),
            label.into(),
            help.into()
        ),
    )
}

fn push_syn(diags: &mut Diagnostics, source: &str, error: syn::Error) {
    for e in error {
        let text = e.to_string();
        let mut parts = text.split(SEP);
        let message = parts.next().unwrap_or_default().to_string();
        let label = parts.next().unwrap_or_default().to_string();
        let help = parts.next().map(str::to_string);
        let span = SourceSpan::from_span(e.span()).or_else(|| Some(SourceSpan::end_of(source)));
        diags.push(Diagnostic {
            message,
            span,
            label,
            help,
        });
    }
}

fn lex_diagnostic(source: &str, span: Span) -> Diagnostic {
    let start = span.start();
    let (line, col) = if start.line == 0 {
        (1, 0)
    } else {
        (start.line, start.column)
    };
    let rest: String = source
        .lines()
        .nth(line.saturating_sub(1))
        .map(|l| l.chars().skip(col).collect())
        .unwrap_or_default();
    let at = Some(SourceSpan::at_position(line, col));
    let first = rest.chars().next();
    let (message, label) = match first {
        Some(c @ ('(' | '[' | '{')) => (
            format!("unclosed delimiter `{c}`"),
            "this delimiter is never closed".to_string(),
        ),
        Some(c @ (')' | ']' | '}')) => (
            format!("unexpected closing delimiter `{c}`"),
            "it does not match any open delimiter".to_string(),
        ),
        Some('"') => (
            "unterminated string".to_string(),
            "the string starts here and is never closed".to_string(),
        ),
        Some('/') if rest.starts_with("/*") => (
            "unterminated block comment".to_string(),
            "the comment starts here and is never closed".to_string(),
        ),
        Some('\'') => (
            "unexpected character `'`".to_string(),
            "quotes are not part of the description language".to_string(),
        ),
        Some(c) if c.is_ascii_digit() => (
            "invalid number".to_string(),
            "expected an integer or decimal literal".to_string(),
        ),
        Some(c) => (
            format!("unexpected character `{c}`"),
            "this character is not part of the description language".to_string(),
        ),
        None => (
            "cannot tokenize the description".to_string(),
            "the tokenizer stopped here".to_string(),
        ),
    };
    Diagnostic::at(message, at).with_label(label)
}

/// Describes the next token, for "expected X, found Y" messages.
fn found(input: ParseStream) -> String {
    match input.cursor().token_tree() {
        Some((tt, _)) => match tt {
            TokenTree::Group(g) => match g.delimiter() {
                Delimiter::Parenthesis => "`(`".into(),
                Delimiter::Brace => "`{`".into(),
                Delimiter::Bracket => "`[`".into(),
                Delimiter::None => "a group".into(),
            },
            TokenTree::Punct(p) => {
                if p.as_char() == '#' {
                    "`#` (a doc comment?)".into()
                } else {
                    format!("`{}`", p.as_char())
                }
            }
            TokenTree::Ident(i) => format!("`{i}`"),
            TokenTree::Literal(l) => {
                let s = l.to_string();
                if s.chars().count() > 24 {
                    let short: String = s.chars().take(20).collect();
                    format!("`{short}...`")
                } else {
                    format!("`{s}`")
                }
            }
        },
        None => match input.span().source_text() {
            Some(t) if SourceSpan::from_span(input.span()).is_some() => format!("`{t}`"),
            _ => "end of file".into(),
        },
    }
}

fn last_span(names: &[Name], default: Span) -> Span {
    names.last().map_or(default, |n| n.span)
}

/// Expects `;`. When the next token is on a later line than `prev` (the
/// item's last token), points at `prev`, where the `;` is missing.
fn expect_semi(input: ParseStream, after: &str, prev: Span) -> syn::Result<Token![;]> {
    if input.peek(Token![;]) {
        return input.parse();
    }
    let next = SourceSpan::from_span(input.span());
    let prev_line = prev.end().line;
    if next.is_none_or(|n| n.line > prev_line) && SourceSpan::from_span(prev).is_some() {
        return Err(err(
            prev,
            format!("expected `;` after {after}"),
            "add `;` after this",
        ));
    }
    Err(err(
        input.span(),
        format!("expected `;` after {after}"),
        format!("found {}", found(input)),
    ))
}

fn expect_eq(input: ParseStream, after: &str) -> syn::Result<Token![=]> {
    if input.peek(Token![=]) && !input.peek(Token![==]) {
        return input.parse();
    }
    Err(err(
        input.span(),
        format!("expected `=` after {after}"),
        format!("found {}", found(input)),
    ))
}

fn parse_name(input: ParseStream, what: &str) -> syn::Result<Name> {
    if input.peek(Ident) {
        let ident: Ident = input.parse()?;
        return Ok(Name {
            text: ident.to_string(),
            span: ident.span(),
        });
    }
    let label = match input.cursor().ident() {
        Some((i, _)) => format!("`{i}` is a reserved word"),
        None => format!("found {}", found(input)),
    };
    Err(err(input.span(), format!("expected {what}"), label))
}

fn join(a: Span, b: Span) -> Span {
    a.join(b).unwrap_or(a)
}

/// Skips the rest of a broken item: up to and including the next `;` or
/// braced group, or up to (not including) the next item keyword after the
/// first token. Always consumes at least one token.
fn skip_item(input: ParseStream, keywords: &[&str]) {
    let _ = input.step(|cursor| {
        let mut c = *cursor;
        let mut first = true;
        while let Some((tt, next)) = c.token_tree() {
            match &tt {
                TokenTree::Punct(p) if p.as_char() == ';' => return Ok(((), next)),
                TokenTree::Group(g) if g.delimiter() == Delimiter::Brace => {
                    return Ok(((), next));
                }
                TokenTree::Ident(i) if !first && keywords.contains(&i.to_string().as_str()) => {
                    return Ok(((), c));
                }
                _ => {}
            }
            first = false;
            c = next;
        }
        Ok(((), c))
    });
}

/// Skips `///` and `//!` doc comments (and reports other attributes).
fn skip_doc_comments(input: ParseStream, errors: &mut Vec<syn::Error>) {
    while input.peek(Token![#]) {
        let attrs = if input.peek2(Token![!]) {
            input.call(syn::Attribute::parse_inner)
        } else {
            input.call(syn::Attribute::parse_outer)
        };
        match attrs {
            Ok(attrs) => {
                for a in attrs {
                    if !a.path().is_ident("doc") {
                        let span = a.pound_token.span;
                        errors.push(err(
                            span,
                            "attributes are not supported",
                            "remove this `#[...]`",
                        ));
                    }
                }
            }
            Err(_) => {
                errors.push(err(
                    input.span(),
                    "unexpected `#`",
                    "expected an item; comments start with `//`",
                ));
                skip_item(input, &[]);
            }
        }
    }
}

/// Parses items one by one with `parse_one`, recovering at item boundaries.
fn parse_items<T>(
    input: ParseStream,
    keywords: &[&str],
    errors: &mut Vec<syn::Error>,
    mut attempted: impl FnMut(String),
    parse_one: impl Fn(ParseStream) -> syn::Result<T>,
) -> Vec<T> {
    let mut items = Vec::new();
    loop {
        skip_doc_comments(input, errors);
        if input.is_empty() {
            break;
        }
        let fork = input.fork();
        match parse_one(&fork) {
            Ok(item) => {
                input.advance_to(&fork);
                items.push(item);
            }
            Err(e) => {
                if let Some((i, _)) = input.cursor().ident() {
                    attempted(i.to_string());
                }
                errors.push(e);
                skip_item(input, keywords);
            }
        }
    }
    items
}

// ---------------------------------------------------------------------------
// Items

struct Raw {
    items: Vec<TopItem>,
    errors: Vec<syn::Error>,
    attempted: Vec<String>,
}

fn parse_raw(input: ParseStream) -> syn::Result<Raw> {
    let mut errors = Vec::new();
    let mut attempted = Vec::new();
    let items = parse_items(
        input,
        TOP_KEYWORDS,
        &mut errors,
        |k| attempted.push(k),
        TopItem::parse,
    );
    // Errors recovered inside braced items.
    let mut items_out = Vec::with_capacity(items.len());
    for mut item in items {
        match &mut item {
            TopItem::Frame(f) => errors.append(&mut f.errors),
            TopItem::Body(b) => errors.append(&mut b.errors),
            TopItem::Rigid(r, errs) => {
                let _ = r;
                errors.append(errs);
            }
            _ => {}
        }
        items_out.push(item);
    }
    errors.sort_by_key(|e| {
        let s = e.span().start();
        (s.line, s.column)
    });
    Ok(Raw {
        items: items_out,
        errors,
        attempted,
    })
}

enum TopItem {
    Model {
        name: Name,
        title: Option<String>,
        span: Span,
    },
    Constants(Vec<Name>, Span),
    /// `accurate_to order K;`: the order and the item's span.
    Accuracy(u8, Span),
    Frame(RawFrame),
    Body(RawBody),
    /// A rigid body and the errors recovered inside it.
    Rigid(RigidBody, Vec<syn::Error>),
    Torque(Torque),
}

impl TopItem {
    fn span(&self) -> Span {
        match self {
            TopItem::Model { span, .. } => *span,
            TopItem::Constants(_, kw) | TopItem::Accuracy(_, kw) => *kw,
            TopItem::Frame(f) => f.kw,
            TopItem::Body(b) => b.kw,
            TopItem::Rigid(r, _) => r.span,
            TopItem::Torque(t) => t.span,
        }
    }
}

impl Parse for TopItem {
    fn parse(input: ParseStream) -> syn::Result<Self> {
        if input.peek(kw::model) {
            let kw: kw::model = input.parse()?;
            let name = parse_name(input, "a model name after `model`")?;
            let (title, prev) = if input.peek(syn::LitStr) {
                let lit = input.parse::<syn::LitStr>()?;
                (Some(lit.value()), lit.span())
            } else {
                (None, name.span)
            };
            expect_semi(input, "the model name", prev)?;
            Ok(TopItem::Model {
                name,
                title,
                span: kw.span,
            })
        } else if input.peek(kw::constants) {
            let kw: kw::constants = input.parse()?;
            let names = parse_name_list(input, "a constant name", kw.span)?;
            expect_semi(input, "the constants", last_span(&names, kw.span))?;
            Ok(TopItem::Constants(names, kw.span))
        } else if input.peek(kw::accurate_to) {
            let kw: kw::accurate_to = input.parse()?;
            if !input.peek(kw::order) {
                return Err(err_help(
                    input.span(),
                    "expected `order` after `accurate_to`",
                    format!("found {}", found(input)),
                    "write e.g. `accurate_to order 3;`",
                ));
            }
            input.parse::<kw::order>()?;
            let lit = accuracy_order(input)?;
            expect_semi(input, "the order", lit.1)?;
            Ok(TopItem::Accuracy(lit.0, join(kw.span, lit.1)))
        } else if input.peek(kw::frame) {
            Ok(TopItem::Frame(input.parse()?))
        } else if input.peek(kw::body) {
            Ok(TopItem::Body(input.parse()?))
        } else if input.peek(kw::rigid) {
            parse_rigid(input)
        } else if input.peek(kw::torque) {
            let kw: kw::torque = input.parse()?;
            let input_name = parse_name(input, "an input name after `torque`")?;
            expect_word(
                input,
                kw::about,
                "about",
                "the torque's input",
                "torque T about a3 on hub;",
            )?;
            let axis = parse_name(input, "a basis vector after `about`")?;
            expect_word(
                input,
                kw::on,
                "on",
                "the torque's axis",
                "torque T about a3 on hub;",
            )?;
            let body = parse_name(input, "a rigid body after `on`")?;
            let semi = expect_semi(input, "the torque", body.span)?;
            Ok(TopItem::Torque(Torque {
                input: input_name,
                axis,
                body,
                span: join(kw.span, semi.span),
            }))
        } else {
            Err(err_help(
                input.span(),
                "expected an item",
                format!("found {}", found(input)),
                "items are `model`, `constants`, `frame`, `body` and `accurate_to`",
            ))
        }
    }
}

/// The order of `accurate_to order K`: one of the derivation's supported
/// orders.
fn accuracy_order(input: ParseStream) -> syn::Result<(u8, Span)> {
    let supported = || {
        crate::derive::SUPPORTED_ORDERS
            .iter()
            .map(|k| format!("`{k}`"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    if !input.peek(syn::LitInt) {
        return Err(err_help(
            input.span(),
            "expected an integer order after `accurate_to order`",
            format!("found {}", found(input)),
            format!("the supported orders are {}", supported()),
        ));
    }
    let lit: syn::LitInt = input.parse()?;
    match lit.base10_parse::<u8>() {
        Ok(k) if crate::derive::SUPPORTED_ORDERS.contains(&k) => Ok((k, lit.span())),
        _ => Err(err_help(
            lit.span(),
            format!("unsupported order `{lit}`"),
            "not an order the derivation supports",
            format!("the supported orders are {}", supported()),
        )),
    }
}

/// `NAME ("," NAME)* ","?` (stops before `;`).
fn parse_name_list(input: ParseStream, what: &str, _after: Span) -> syn::Result<Vec<Name>> {
    let mut names = vec![parse_name(input, what)?];
    while input.peek(Token![,]) {
        input.parse::<Token![,]>()?;
        if input.peek(Token![;]) {
            break;
        }
        names.push(parse_name(input, what)?);
    }
    Ok(names)
}

struct RawFrame {
    kw: Span,
    name: Name,
    items: Vec<FrameItem>,
    errors: Vec<syn::Error>,
    close: Span,
}

enum FrameItem {
    Basis(Vec<Name>, Span),
    Angular(Name, [Name; 3], Span),
    Base(Name, [Name; 3], Span),
    Free(FreeDecl),
}

impl Parse for RawFrame {
    fn parse(input: ParseStream) -> syn::Result<Self> {
        let kw: kw::frame = input.parse()?;
        let name = parse_name(input, "a frame name after `frame`")?;
        if !input.peek(syn::token::Brace) {
            return Err(err(
                input.span(),
                "expected `{` after the frame name",
                format!("found {}", found(input)),
            ));
        }
        let content;
        let brace = syn::braced!(content in input);
        let mut errors = Vec::new();
        let items = parse_items(
            &content,
            FRAME_KEYWORDS,
            &mut errors,
            |_| {},
            FrameItem::parse,
        );
        Ok(RawFrame {
            kw: kw.span,
            name,
            items,
            errors,
            close: brace.span.close(),
        })
    }
}

fn parse_triple(input: ParseStream, what: &str) -> syn::Result<[Name; 3]> {
    if !input.peek(syn::token::Paren) {
        return Err(err(
            input.span(),
            format!("expected `(` before the {what}"),
            format!("found {}", found(input)),
        ));
    }
    let content;
    let paren = syn::parenthesized!(content in input);
    let mut names = Vec::new();
    while !content.is_empty() {
        names.push(parse_name(&content, &format!("a {what} name"))?);
        if content.is_empty() {
            break;
        }
        if !content.peek(Token![,]) {
            return Err(err(
                content.span(),
                "expected `,` or `)`",
                format!("found {}", found(&content)),
            ));
        }
        content.parse::<Token![,]>()?;
    }
    let n = names.len();
    names.try_into().map_err(|_| {
        err(
            paren.span.join(),
            format!("expected 3 {what}s"),
            format!("found {n}"),
        )
    })
}

impl Parse for FrameItem {
    fn parse(input: ParseStream) -> syn::Result<Self> {
        if input.peek(kw::basis) {
            let kw: kw::basis = input.parse()?;
            let names = parse_name_list(input, "a basis vector name", kw.span)?;
            expect_semi(input, "the basis vectors", last_span(&names, kw.span))?;
            Ok(FrameItem::Basis(names, kw.span))
        } else if input.peek(kw::angular_velocity) {
            let kw: kw::angular_velocity = input.parse()?;
            let name = parse_name(input, "a vector name after `angular_velocity`")?;
            expect_eq(input, "the angular velocity's name")?;
            let comps = parse_triple(input, "component signal")?;
            expect_semi(input, "the angular velocity", comps[2].span)?;
            Ok(FrameItem::Angular(name, comps, kw.span))
        } else if input.peek(kw::base_velocity) {
            let kw: kw::base_velocity = input.parse()?;
            let name = parse_name(input, "a vector name after `base_velocity`")?;
            expect_eq(input, "the base velocity's name")?;
            let comps = parse_triple(input, "component signal")?;
            expect_semi(input, "the base velocity", comps[2].span)?;
            Ok(FrameItem::Base(name, comps, kw.span))
        } else if input.peek(kw::free) {
            let kw: kw::free = input.parse()?;
            let speed = parse_name(input, "a velocity component after `free`")?;
            let keyword = if input.peek(kw::angle) || input.peek(kw::position) {
                parse_name(input, "`angle` or `position`")?
            } else {
                return Err(err_help(
                    input.span(),
                    format!("expected `angle` or `position` after `free {}`", speed.text),
                    format!("found {}", found(input)),
                    format!(
                        "name the generalized coordinate, e.g. `free {} angle theta3;`",
                        speed.text
                    ),
                ));
            };
            let coordinate = parse_name(
                input,
                &format!("a coordinate name after `{}`", keyword.text),
            )?;
            let semi = expect_semi(input, "the free speed", coordinate.span)?;
            Ok(FrameItem::Free(FreeDecl {
                speed,
                keyword,
                coordinate,
                span: join(kw.span, semi.span),
            }))
        } else {
            Err(err_help(
                input.span(),
                "expected a frame item",
                format!("found {}", found(input)),
                "frame items are `basis`, `angular_velocity` and `base_velocity`",
            ))
        }
    }
}

struct RawBody {
    kw: Span,
    name: Name,
    var: Name,
    lower: Expr,
    upper: Expr,
    items: Vec<BodyItem>,
    errors: Vec<syn::Error>,
}

enum BodyItem {
    Density(Expr, Span),
    Field(FieldDecl),
    Let(Let),
    Displacement(Let, Span),
    Position(Let, Span),
    Velocity(Velocity, Span),
    StrainEnergy(Expr, Span),
    Dissipation(Expr, Span),
    PointMass(PointMass),
    Hand(HandStated),
    Force(Force),
}

impl Parse for RawBody {
    fn parse(input: ParseStream) -> syn::Result<Self> {
        let kw: kw::body = input.parse()?;
        let name = parse_name(input, "a body name after `body`")?;
        if !input.peek(kw::on) {
            return Err(err_help(
                input.span(),
                "expected `on` after the body name",
                format!("found {}", found(input)),
                "write the domain as `body beam on x in 0..L { ... }`",
            ));
        }
        input.parse::<kw::on>()?;
        let var = parse_name(input, "the spatial variable after `on`")?;
        if !input.peek(Token![in]) {
            return Err(err_help(
                input.span(),
                "expected `in` after the spatial variable",
                format!("found {}", found(input)),
                "write the domain as `body beam on x in 0..L { ... }`",
            ));
        }
        input.parse::<Token![in]>()?;
        let lower = parse_expr(input)?;
        if !input.peek(Token![..]) || input.peek(Token![..=]) || input.peek(Token![...]) {
            let found = if input.peek(Token![..=]) {
                "found `..=`".to_string()
            } else if input.peek(Token![...]) {
                "found `...`".to_string()
            } else {
                format!("found {}", found(input))
            };
            return Err(err_help(
                input.span(),
                "expected `..` in the domain",
                found,
                "write the domain as `0..L`",
            ));
        }
        input.parse::<Token![..]>()?;
        let upper = parse_expr(input)?;
        if !input.peek(syn::token::Brace) {
            return Err(err(
                input.span(),
                "expected `{` after the domain",
                format!("found {}", found(input)),
            ));
        }
        let content;
        syn::braced!(content in input);
        let mut errors = Vec::new();
        let items = parse_items(
            &content,
            BODY_KEYWORDS,
            &mut errors,
            |_| {},
            BodyItem::parse,
        );
        Ok(RawBody {
            kw: kw.span,
            name,
            var,
            lower,
            upper,
            items,
            errors,
        })
    }
}

fn parse_named_def(input: ParseStream, what: &str) -> syn::Result<Let> {
    let name = parse_name(input, &format!("a name after `{what}`"))?;
    expect_eq(input, &format!("`{what} {}`", name.text))?;
    let value = parse_expr(input)?;
    expect_semi(
        input,
        &format!("the definition of `{}`", name.text),
        full_span(&value),
    )?;
    Ok(Let { name, value })
}

impl Parse for BodyItem {
    fn parse(input: ParseStream) -> syn::Result<Self> {
        if input.peek(kw::density) {
            let kw: kw::density = input.parse()?;
            if input.peek(Token![=]) {
                input.parse::<Token![=]>()?;
            }
            let e = parse_expr(input)?;
            expect_semi(input, "the density", full_span(&e))?;
            Ok(BodyItem::Density(e, kw.span))
        } else if input.peek(kw::field) {
            input.parse::<kw::field>()?;
            let name = parse_name(input, "a field name after `field`")?;
            expect_eq(input, &format!("`field {}`", name.text))?;
            let family = parse_name(input, "a mode family (`axial`, `bending`, ...)")?;
            if !input.peek(syn::token::Paren) {
                return Err(err_help(
                    input.span(),
                    "expected `(` after the mode family",
                    format!("found {}", found(input)),
                    format!("write `{}(mu)` or `{}(3)`", family.text, family.text),
                ));
            }
            let content;
            let paren = syn::parenthesized!(content in input);
            let count = parse_mode_count(&content, paren.span.join())?;
            expect_semi(
                input,
                &format!("the field `{}`", name.text),
                paren.span.close(),
            )?;
            Ok(BodyItem::Field(FieldDecl {
                name,
                family,
                count,
            }))
        } else if input.peek(Token![let]) {
            input.parse::<Token![let]>()?;
            Ok(BodyItem::Let(parse_named_def(input, "let")?))
        } else if input.peek(kw::displacement) {
            let kw: kw::displacement = input.parse()?;
            Ok(BodyItem::Displacement(
                parse_named_def(input, "displacement")?,
                kw.span,
            ))
        } else if input.peek(kw::position) {
            let kw: kw::position = input.parse()?;
            Ok(BodyItem::Position(
                parse_named_def(input, "position")?,
                kw.span,
            ))
        } else if input.peek(kw::velocity) {
            let kw: kw::velocity = input.parse()?;
            if input.peek(kw::auto) {
                let auto: kw::auto = input.parse()?;
                expect_semi(input, "`velocity auto`", auto.span)?;
                return Ok(BodyItem::Velocity(
                    Velocity::Auto(join(kw.span, auto.span)),
                    kw.span,
                ));
            }
            if !input.peek(Token![=]) {
                return Err(err(
                    input.span(),
                    "expected `=` or `auto` after `velocity`",
                    format!("found {}", found(input)),
                ));
            }
            input.parse::<Token![=]>()?;
            let e = parse_expr(input)?;
            expect_semi(input, "the velocity", full_span(&e))?;
            Ok(BodyItem::Velocity(Velocity::Given(e), kw.span))
        } else if input.peek(kw::strain_energy) {
            let kw: kw::strain_energy = input.parse()?;
            expect_eq(input, "`strain_energy`")?;
            let e = parse_expr(input)?;
            expect_semi(input, "the strain energy", full_span(&e))?;
            Ok(BodyItem::StrainEnergy(e, kw.span))
        } else if input.peek(kw::dissipation) {
            let kw: kw::dissipation = input.parse()?;
            expect_eq(input, "`dissipation`")?;
            let e = parse_expr(input)?;
            expect_semi(input, "the dissipation", full_span(&e))?;
            Ok(BodyItem::Dissipation(e, kw.span))
        } else if input.peek(kw::point_mass) {
            let kw: kw::point_mass = input.parse()?;
            let mass = parse_expr(input)?;
            if !input.peek(kw::at) {
                return Err(err_help(
                    input.span(),
                    "expected `at` after the point mass",
                    format!("found {}", found(input)),
                    "write `point_mass m_tip at L;`",
                ));
            }
            input.parse::<kw::at>()?;
            let at = parse_expr(input)?;
            let semi = expect_semi(input, "the point mass", full_span(&at))?;
            Ok(BodyItem::PointMass(PointMass {
                mass,
                at,
                span: join(kw.span, semi.span),
            }))
        } else if input.peek(kw::force) {
            let kw: kw::force = input.parse()?;
            let input_name = parse_name(input, "an input name after `force`")?;
            expect_word(
                input,
                kw::at,
                "at",
                "the force's input",
                "force F at L along a2;",
            )?;
            let at = parse_expr(input)?;
            expect_word(
                input,
                kw::along,
                "along",
                "the force's point",
                "force F at L along a2;",
            )?;
            let axis = parse_name(input, "a basis vector after `along`")?;
            let semi = expect_semi(input, "the force", axis.span)?;
            Ok(BodyItem::Force(Force {
                input: input_name,
                at,
                axis,
                span: join(kw.span, semi.span),
            }))
        } else if input.peek(kw::check) || input.peek(Token![use]) {
            let (mode, start) = if input.peek(kw::check) {
                (HandMode::Check, input.parse::<kw::check>()?.span)
            } else {
                (HandMode::Use, input.parse::<Token![use]>()?.span)
            };
            let word = if mode == HandMode::Check {
                "check"
            } else {
                "use"
            };
            let target = if input.peek(kw::partial_velocity) {
                input.parse::<kw::partial_velocity>()?;
                if !input.peek(syn::token::Paren) {
                    return Err(err(
                        input.span(),
                        "expected `(` after `partial_velocity`",
                        format!("found {}", found(input)),
                    ));
                }
                let content;
                syn::parenthesized!(content in input);
                let f = parse_name(&content, "a field name")?;
                if !content.is_empty() {
                    return Err(err(
                        content.span(),
                        "expected `)` after the field name",
                        format!("found {}", found(&content)),
                    ));
                }
                HandTarget::PartialVelocity(f)
            } else if input.peek(kw::acceleration) {
                HandTarget::Acceleration(input.parse::<kw::acceleration>()?.span)
            } else {
                return Err(err(
                    input.span(),
                    format!("expected `partial_velocity(FIELD)` or `acceleration` after `{word}`"),
                    format!("found {}", found(input)),
                ));
            };
            expect_eq(input, "the hand-stated item")?;
            let value = parse_expr(input)?;
            let semi = expect_semi(input, "the hand-stated item", full_span(&value))?;
            Ok(BodyItem::Hand(HandStated {
                mode,
                target,
                value,
                span: join(start, semi.span),
            }))
        } else {
            Err(err_help(
                input.span(),
                "expected a body item",
                format!("found {}", found(input)),
                "body items are `density`, `field`, `let`, `displacement`, `position`, \
                 `velocity`, `strain_energy`, `dissipation`, `point_mass`, `check` and `use`",
            ))
        }
    }
}

fn parse_mode_count(content: ParseStream, group: Span) -> syn::Result<ModeCount> {
    let count = if content.peek(Token![-]) {
        let minus: Token![-] = content.parse()?;
        let rest: TokenStream = content.parse()?;
        let end = rest.into_iter().last().map_or(minus.span, |t| t.span());
        return Err(err(
            join(minus.span, end),
            "negative mode count",
            "a field needs a positive number of modes",
        ));
    } else if content.peek(syn::LitInt) {
        let lit: syn::LitInt = content.parse()?;
        if !lit.suffix().is_empty() {
            return Err(err(
                lit.span(),
                "number literals cannot have a suffix",
                format!("found `{lit}`"),
            ));
        }
        let n = lit.base10_parse::<u32>().map_err(|_| {
            err(
                lit.span(),
                "mode count too large",
                format!("`{lit}` does not fit in 32 bits"),
            )
        })?;
        ModeCount::Fixed(n, lit.span())
    } else if content.peek(Ident) {
        ModeCount::Param(parse_name(content, "a mode count")?)
    } else {
        return Err(err_help(
            if content.is_empty() {
                group
            } else {
                content.span()
            },
            "expected a mode count",
            format!("found {}", found(content)),
            "write a count parameter (`bending(mu2)`) or a positive integer (`bending(3)`)",
        ));
    };
    if !content.is_empty() {
        return Err(err(
            content.span(),
            "expected `)` after the mode count",
            format!("found {}", found(content)),
        ));
    }
    Ok(count)
}

// ---------------------------------------------------------------------------
// Expressions

/// Parses one expression (exposed so other phases can parse snippets).
///
/// # Errors
///
/// A syntax error in the expression.
pub fn parse_expr(input: ParseStream) -> syn::Result<Expr> {
    Ok(sum(input, 0)?.0)
}

type Parsed = (Expr, usize);

fn nest_check(input: ParseStream, nesting: usize) -> syn::Result<()> {
    if nesting > MAX_NESTING {
        return Err(err(
            input.span(),
            "expression nested too deeply",
            format!("more than {MAX_NESTING} levels of parentheses, calls or signs"),
        ));
    }
    Ok(())
}

fn binary(op: BinOp, lhs: Parsed, rhs: Parsed, span: Span) -> syn::Result<Parsed> {
    let depth = lhs.1.max(rhs.1) + 1;
    if depth > MAX_TREE_DEPTH {
        return Err(err(
            span,
            "expression too long",
            format!("more than {MAX_TREE_DEPTH} operators in a row; split it with `let`"),
        ));
    }
    Ok((
        Expr::Binary {
            op,
            lhs: Box::new(lhs.0),
            rhs: Box::new(rhs.0),
            span,
        },
        depth,
    ))
}

fn sum(input: ParseStream, nesting: usize) -> syn::Result<Parsed> {
    let mut lhs = product(input, nesting)?;
    loop {
        let (op, span) = if input.peek(Token![+]) && !input.peek(Token![+=]) {
            (BinOp::Add, input.parse::<Token![+]>()?.span)
        } else if input.peek(Token![-]) && !input.peek(Token![->]) && !input.peek(Token![-=]) {
            (BinOp::Sub, input.parse::<Token![-]>()?.span)
        } else {
            return Ok(lhs);
        };
        let rhs = product(input, nesting)?;
        lhs = binary(op, lhs, rhs, span)?;
    }
}

fn product(input: ParseStream, nesting: usize) -> syn::Result<Parsed> {
    let mut lhs = unary(input, nesting)?;
    loop {
        let (op, span) = if input.peek(Token![*]) && !input.peek(Token![*=]) {
            (BinOp::Mul, input.parse::<Token![*]>()?.span)
        } else if input.peek(Token![/]) && !input.peek(Token![/=]) {
            (BinOp::Div, input.parse::<Token![/]>()?.span)
        } else {
            return Ok(lhs);
        };
        let rhs = unary(input, nesting)?;
        lhs = binary(op, lhs, rhs, span)?;
    }
}

fn unary(input: ParseStream, nesting: usize) -> syn::Result<Parsed> {
    if input.peek(Token![-]) {
        nest_check(input, nesting + 1)?;
        let minus: Token![-] = input.parse()?;
        let (e, depth) = unary(input, nesting + 1)?;
        return Ok((
            Expr::Neg {
                expr: Box::new(e),
                span: minus.span,
            },
            depth + 1,
        ));
    }
    if input.peek(Token![+]) {
        return Err(err(
            input.span(),
            "unary `+` is not supported",
            "remove the `+`",
        ));
    }
    power(input, nesting)
}

fn power(input: ParseStream, nesting: usize) -> syn::Result<Parsed> {
    let base = primary(input, nesting)?;
    if !input.peek(Token![^]) || input.peek(Token![^=]) {
        return Ok(base);
    }
    let caret: Token![^] = input.parse()?;
    nest_check(input, nesting + 1)?;
    let exponent = unary(input, nesting + 1)?;
    match &exponent.0 {
        Expr::Number { den: 1, num, .. } if *num >= 0 => {}
        other => {
            let span = full_span(other);
            return Err(err(
                span,
                "the exponent must be a non-negative integer literal",
                format!("found {}", describe_expr(other)),
            ));
        }
    }
    binary(BinOp::Pow, base, exponent, caret.span)
}

fn describe_expr(e: &Expr) -> String {
    match full_span(e).source_text() {
        Some(t) if t.chars().count() <= 30 => format!("`{t}`"),
        _ => "an expression".into(),
    }
}

/// The span of a whole expression (from its leftmost to its rightmost token,
/// parentheses around the whole excepted).
#[must_use]
pub fn full_span(e: &Expr) -> Span {
    // Iterative on the right spine: left-deep chains are the long ones.
    let start = leftmost(e);
    let end = rightmost(e);
    join(start, end)
}

fn leftmost(mut e: &Expr) -> Span {
    loop {
        match e {
            Expr::Binary { lhs, .. } => e = lhs,
            other => return other.span(),
        }
    }
}

fn rightmost(mut e: &Expr) -> Span {
    loop {
        match e {
            Expr::Binary { rhs, .. } => e = rhs,
            Expr::Neg { expr, .. } => e = expr,
            other => return other.span(),
        }
    }
}

fn primary(input: ParseStream, nesting: usize) -> syn::Result<Parsed> {
    if input.peek(syn::LitInt) || input.peek(syn::LitFloat) {
        let lit: syn::Lit = input.parse()?;
        let (digits, suffix, span) = match &lit {
            syn::Lit::Int(i) => (
                i.base10_digits().to_string(),
                i.suffix().to_string(),
                i.span(),
            ),
            syn::Lit::Float(f) => (
                f.base10_digits().to_string(),
                f.suffix().to_string(),
                f.span(),
            ),
            other => {
                return Err(err(other.span(), "expected a number", "found a literal"));
            }
        };
        if !suffix.is_empty() {
            return Err(err(
                span,
                "number literals cannot have a suffix",
                format!("remove `{suffix}`"),
            ));
        }
        let Some((num, den)) = rational(&digits) else {
            return Err(err(
                span,
                "number out of range",
                "numerator and denominator must fit in 64 bits when kept exact",
            ));
        };
        return Ok((Expr::Number { num, den, span }, 1));
    }
    if input.peek(Ident) {
        let ident: Ident = input.parse()?;
        let name = Name {
            text: ident.to_string(),
            span: ident.span(),
        };
        if !input.peek(syn::token::Paren) {
            return Ok((Expr::Ident(name), 1));
        }
        nest_check(input, nesting + 1)?;
        let content;
        let paren = syn::parenthesized!(content in input);
        let mut args = Vec::new();
        let mut depth = 1;
        while !content.is_empty() {
            let (arg, d) = sum(&content, nesting + 1)?;
            depth = depth.max(d + 1);
            args.push(arg);
            if content.is_empty() {
                break;
            }
            if !content.peek(Token![,]) {
                return Err(err(
                    content.span(),
                    format!("expected `,` or `)` in the arguments of `{}`", name.text),
                    format!("found {}", found(&content)),
                ));
            }
            content.parse::<Token![,]>()?;
        }
        let span = join(name.span, paren.span.close());
        return Ok((
            Expr::Call {
                func: name,
                args,
                span,
            },
            depth,
        ));
    }
    if input.peek(syn::token::Paren) {
        nest_check(input, nesting + 1)?;
        let content;
        let paren = syn::parenthesized!(content in input);
        if content.is_empty() {
            return Err(err(
                paren.span.join(),
                "expected an expression",
                "found empty parentheses",
            ));
        }
        let inner = sum(&content, nesting + 1)?;
        if content.peek(Token![,]) {
            return Err(err_help(
                paren.span.join(),
                "unexpected tuple",
                "tuples are only allowed in the frame declaration",
                "build vectors from the basis, e.g. `w1 * a1 + w2 * a2`",
            ));
        }
        if !content.is_empty() {
            return Err(err(
                content.span(),
                "expected an operator or `)`",
                format!("found {}", found(&content)),
            ));
        }
        return Ok(inner);
    }
    let label = match input.cursor().ident() {
        Some((i, _)) => format!("found `{i}`, which is a reserved word"),
        None => format!("found {}", found(input)),
    };
    Err(err(input.span(), "expected an expression", label))
}

fn gcd(mut a: i128, mut b: i128) -> i128 {
    while b != 0 {
        let t = a % b;
        a = b;
        b = t;
    }
    a.abs()
}

/// An exact rational from the base-10 digits of a literal (`12`, `0.5`,
/// `1e-3`, `2.5E4`), reduced; `None` if it does not fit in `i64 / i64`.
#[must_use]
pub fn rational(digits: &str) -> Option<(i64, i64)> {
    let (mantissa, exp) = match digits.find(['e', 'E']) {
        Some(i) => (&digits[..i], digits[i + 1..].parse::<i64>().ok()?),
        None => (digits, 0),
    };
    let (int_part, frac_part) = match mantissa.find('.') {
        Some(i) => (&mantissa[..i], &mantissa[i + 1..]),
        None => (mantissa, ""),
    };
    let all: String = format!("{int_part}{frac_part}");
    if all.is_empty() || !all.chars().all(|c| c.is_ascii_digit()) {
        return None;
    }
    let mut exp10 = exp.checked_sub(i64::try_from(frac_part.len()).ok()?)?;
    let mut sig = all.trim_start_matches('0');
    if sig.is_empty() {
        return Some((0, 1));
    }
    while let Some(stripped) = sig.strip_suffix('0') {
        sig = stripped;
        exp10 = exp10.checked_add(1)?;
    }
    if sig.len() > 30 || exp10.abs() > 40 {
        return None;
    }
    let m: i128 = sig.parse().ok()?;
    let pow = 10i128.checked_pow(u32::try_from(exp10.unsigned_abs()).ok()?)?;
    let (num, den) = if exp10 >= 0 {
        (m.checked_mul(pow)?, 1)
    } else {
        (m, pow)
    };
    let g = gcd(num, den);
    let (num, den) = (num / g, den / g);
    Some((i64::try_from(num).ok()?, i64::try_from(den).ok()?))
}

// ---------------------------------------------------------------------------
// Assembly

fn line_of(span: Span) -> usize {
    span.start().line
}

fn dup(diags: &mut Diagnostics, span: Span, what: &str, first: Span) {
    diags.push(
        Diagnostic::new(format!("duplicate `{what}` item"), span)
            .with_label(format!("`{what}` is already given"))
            .with_help(format!("first given on line {}", line_of(first))),
    );
}

fn assemble(
    items: Vec<TopItem>,
    attempted: &[String],
    had_errors: bool,
    source: &str,
    diags: &mut Diagnostics,
) -> Option<Model> {
    let mut model: Option<(Name, Option<String>, Span)> = None;
    let mut constants = Vec::new();
    let mut frame: Option<(Frame, Span)> = None;
    let mut body: Option<(Body, Span)> = None;
    let mut accuracy: Option<crate::ast::Accuracy> = None;
    let mut rigid_bodies: Vec<RigidBody> = Vec::new();
    let mut torques = Vec::new();
    let tried = |k: &str| attempted.iter().any(|a| a == k);
    let items_empty = items.is_empty();
    let mut frame_seen = false;
    let has_model = items.iter().any(|i| matches!(i, TopItem::Model { .. })) || tried("model");
    if let Some(first) = items.first()
        && !matches!(first, TopItem::Model { .. })
    {
        let (msg, label) = if has_model {
            ("`model` must be the first item", "found another item first")
        } else {
            ("missing `model` item", "expected `model NAME;` before this")
        };
        diags.push(
            Diagnostic::new(msg, first.span())
                .with_label(label)
                .with_help("start the description with e.g. `model cl;`"),
        );
    }
    for item in items {
        match item {
            TopItem::Model { name, title, span } => {
                if let Some((_, _, first)) = &model {
                    dup(diags, span, "model", *first);
                } else {
                    model = Some((name, title, span));
                }
            }
            TopItem::Constants(mut names, _) => constants.append(&mut names),
            TopItem::Accuracy(order, span) => {
                if let Some(first) = &accuracy {
                    dup(diags, span, "accurate_to", first.span);
                } else {
                    accuracy = Some(crate::ast::Accuracy { order, span });
                }
            }
            TopItem::Frame(raw) => {
                frame_seen = true;
                let kw = raw.kw;
                let f = assemble_frame(raw, diags);
                if let Some((_, first)) = &frame {
                    dup(diags, kw, "frame", *first);
                } else if let Some(f) = f {
                    frame = Some((f, kw));
                }
            }
            TopItem::Rigid(r, _) => {
                if let Some(first) = rigid_bodies.iter().find(|b| b.name == r.name) {
                    diags.push(
                        Diagnostic::new(
                            format!("duplicate rigid body `{}`", r.name.text),
                            r.name.span,
                        )
                        .with_label("a rigid body of this name is already given")
                        .with_help(format!("first given on line {}", line_of(first.span))),
                    );
                } else {
                    rigid_bodies.push(r);
                }
            }
            TopItem::Torque(t) => torques.push(t),
            TopItem::Body(raw) => {
                let kw = raw.kw;
                let b = assemble_body(raw, diags);
                if let Some((_, first)) = &body {
                    diags.push(
                        Diagnostic::new("duplicate `body` item", kw)
                            .with_label("only one body is supported")
                            .with_help(format!("the first body is on line {}", line_of(*first))),
                    );
                } else {
                    body = Some((b, kw));
                }
            }
        }
    }
    let end = Some(SourceSpan::end_of(source));
    let model_span = model.as_ref().map(|m| m.0.span);
    let at_model = |msg: &str, label: &str, help: &str| {
        let d = match model_span {
            Some(s) => Diagnostic::new(msg, s),
            None => Diagnostic::at(msg, end),
        };
        d.with_label(label).with_help(help)
    };
    if !has_model && items_empty && !had_errors {
        diags.push(
            Diagnostic::at("missing `model` item", Some(SourceSpan::at_position(1, 0)))
                .with_label("a description starts with `model NAME;`")
                .with_help("add e.g. `model cl;` as the first line"),
        );
    }
    if frame.is_none() && !frame_seen && !tried("frame") {
        diags.push(at_model(
            "missing `frame` item",
            "the model has no moving frame",
            "add `frame A { basis a1, a2, a3; }`",
        ));
    }
    if body.is_none() && !tried("body") {
        diags.push(at_model(
            "missing `body` item",
            "the model has no body",
            "add `body beam on x in 0..L { ... }`",
        ));
    }
    let (name, title, _) = model?;
    Some(Model {
        name,
        title,
        frame: frame?.0,
        constants,
        body: body?.0,
        accuracy,
        rigid_bodies,
        torques,
    })
}

fn default_name(text: &str, span: Span) -> Name {
    Name {
        text: text.to_string(),
        span,
    }
}

fn assemble_frame(raw: RawFrame, diags: &mut Diagnostics) -> Option<Frame> {
    let mut basis: Option<([Name; 3], Span)> = None;
    let mut angular: Option<(Name, [Name; 3], Span)> = None;
    let mut base: Option<(Name, [Name; 3], Span)> = None;
    let mut free = Vec::new();
    let mut basis_failed = false;
    for item in raw.items {
        match item {
            FrameItem::Basis(names, span) => {
                if let Some((_, first)) = &basis {
                    dup(diags, span, "basis", *first);
                    continue;
                }
                let n = names.len();
                let whole = names
                    .first()
                    .zip(names.last())
                    .map_or(span, |(a, b)| join(a.span, b.span));
                match <[Name; 3]>::try_from(names) {
                    Ok(b) => basis = Some((b, span)),
                    Err(_) => {
                        basis_failed = true;
                        diags.push(
                            Diagnostic::new("a basis needs exactly 3 vectors", whole)
                                .with_label(format!("found {n}")),
                        );
                    }
                }
            }
            FrameItem::Angular(name, comps, span) => {
                if let Some((_, _, first)) = &angular {
                    dup(diags, span, "angular_velocity", *first);
                } else {
                    angular = Some((name, comps, span));
                }
            }
            FrameItem::Free(f) => free.push(f),
            FrameItem::Base(name, comps, span) => {
                if let Some((_, _, first)) = &base {
                    dup(diags, span, "base_velocity", *first);
                } else {
                    base = Some((name, comps, span));
                }
            }
        }
    }
    if basis.is_none() && !basis_failed && raw.errors.is_empty() {
        diags.push(
            Diagnostic::new(
                format!("frame `{}` has no `basis`", raw.name.text),
                raw.name.span,
            )
            .with_label("missing `basis a1, a2, a3;`")
            .with_help("add `basis a1, a2, a3;` inside the frame"),
        );
    }
    let _ = raw.close;
    let at = raw.name.span;
    let (w, w_components) = angular.map_or_else(
        || {
            (
                default_name("w", at),
                [
                    default_name("w1", at),
                    default_name("w2", at),
                    default_name("w3", at),
                ],
            )
        },
        |(n, c, _)| (n, c),
    );
    let (v, v_components) = base.map_or_else(
        || {
            (
                default_name("vO", at),
                [
                    default_name("v1", at),
                    default_name("v2", at),
                    default_name("v3", at),
                ],
            )
        },
        |(n, c, _)| (n, c),
    );
    Some(Frame {
        name: raw.name,
        basis: basis?.0,
        angular_velocity: w,
        w_components,
        base_velocity: v,
        v_components,
        free,
    })
}

fn assemble_body(raw: RawBody, diags: &mut Diagnostics) -> Body {
    let mut body = Body {
        name: raw.name,
        var: raw.var,
        lower: raw.lower,
        upper: raw.upper,
        density: None,
        fields: Vec::new(),
        lets: Vec::new(),
        displacement: None,
        position: None,
        velocity: None,
        strain_energy: None,
        dissipation: None,
        point_masses: Vec::new(),
        hand_stated: Vec::new(),
        forces: Vec::new(),
    };
    let mut density_kw = None;
    let mut displacement_kw = None;
    let mut position_kw = None;
    let mut velocity_kw = None;
    let mut strain_kw = None;
    let mut dissipation_kw = None;
    for item in raw.items {
        match item {
            BodyItem::Density(e, kw) => {
                if let Some(first) = density_kw {
                    dup(diags, kw, "density", first);
                } else {
                    density_kw = Some(kw);
                    body.density = Some(e);
                }
            }
            BodyItem::Field(f) => body.fields.push(f),
            BodyItem::Let(l) => body.lets.push(l),
            BodyItem::Displacement(l, kw) => {
                if let Some(first) = displacement_kw {
                    dup(diags, kw, "displacement", first);
                } else {
                    displacement_kw = Some(kw);
                    body.displacement = Some(l);
                }
            }
            BodyItem::Position(l, kw) => {
                if let Some(first) = position_kw {
                    dup(diags, kw, "position", first);
                } else {
                    position_kw = Some(kw);
                    body.position = Some(l);
                }
            }
            BodyItem::Velocity(v, kw) => {
                if let Some(first) = velocity_kw {
                    dup(diags, kw, "velocity", first);
                } else {
                    velocity_kw = Some(kw);
                    body.velocity = Some(v);
                }
            }
            BodyItem::StrainEnergy(e, kw) => {
                if let Some(first) = strain_kw {
                    dup(diags, kw, "strain_energy", first);
                } else {
                    strain_kw = Some(kw);
                    body.strain_energy = Some(e);
                }
            }
            BodyItem::Dissipation(e, kw) => {
                if let Some(first) = dissipation_kw {
                    dup(diags, kw, "dissipation", first);
                } else {
                    dissipation_kw = Some(kw);
                    body.dissipation = Some(e);
                }
            }
            BodyItem::PointMass(p) => body.point_masses.push(p),
            BodyItem::Hand(h) => body.hand_stated.push(h),
            BodyItem::Force(f) => body.forces.push(f),
        }
    }
    body
}

/// Expects the keyword `word` (peeked with `peek`), in an item written like
/// `example`.
fn expect_word<T: syn::parse::Peek>(
    input: ParseStream,
    peek: T,
    word: &str,
    after: &str,
    example: &str,
) -> syn::Result<()> {
    if input.peek(peek) {
        let _: Ident = input.parse()?;
        return Ok(());
    }
    Err(err_help(
        input.span(),
        format!("expected `{word}` after {after}"),
        format!("found {}", found(input)),
        format!("write e.g. `{example}`"),
    ))
}

/// `rigid NAME in FRAME { rigid_item* }`.
fn parse_rigid(input: ParseStream) -> syn::Result<TopItem> {
    let kw: kw::rigid = input.parse()?;
    let name = parse_name(input, "a rigid body name after `rigid`")?;
    if !input.peek(Token![in]) {
        return Err(err_help(
            input.span(),
            "expected `in` after the rigid body's name",
            format!("found {}", found(input)),
            "write e.g. `rigid hub in A { inertia J about a3; }`",
        ));
    }
    input.parse::<Token![in]>()?;
    let frame = parse_name(input, "a frame name after `in`")?;
    if !input.peek(syn::token::Brace) {
        return Err(err(
            input.span(),
            "expected `{` after the rigid body's frame",
            format!("found {}", found(input)),
        ));
    }
    let content;
    syn::braced!(content in input);
    let mut errors = Vec::new();
    let items = parse_items(&content, RIGID_KEYWORDS, &mut errors, |_| {}, rigid_item);
    let mut body = RigidBody {
        name,
        frame,
        inertia: Vec::new(),
        mass: None,
        span: kw.span,
    };
    for item in items {
        match item {
            RigidItem::Inertia(i) => body.inertia.push(i),
            RigidItem::Mass(m) => {
                if let Some(first) = &body.mass {
                    errors.push(err_help(
                        m.span,
                        "duplicate `mass` item",
                        "`mass` is already given",
                        format!("first given on line {}", line_of(first.span)),
                    ));
                } else {
                    body.mass = Some(m);
                }
            }
        }
    }
    Ok(TopItem::Rigid(body, errors))
}

enum RigidItem {
    Inertia(Inertia),
    Mass(RigidMass),
}

fn rigid_item(input: ParseStream) -> syn::Result<RigidItem> {
    if input.peek(kw::inertia) {
        let kw: kw::inertia = input.parse()?;
        if input.peek(Token![=]) {
            input.parse::<Token![=]>()?;
            if !input.peek(syn::token::Paren) {
                return Err(err_help(
                    input.span(),
                    "expected `(` after `inertia =`",
                    format!("found {}", found(input)),
                    "write `inertia = (I11, I22, I33);` or `inertia = (I11, I22, I33, I12, I23, I31);`",
                ));
            }
            let content;
            let paren = syn::parenthesized!(content in input);
            let mut components = Vec::new();
            while !content.is_empty() {
                components.push(parse_expr(&content)?);
                if content.is_empty() {
                    break;
                }
                if !content.peek(Token![,]) {
                    return Err(err(
                        content.span(),
                        "expected `,` or `)`",
                        format!("found {}", found(&content)),
                    ));
                }
                content.parse::<Token![,]>()?;
            }
            if components.len() != 3 && components.len() != 6 {
                return Err(err_help(
                    paren.span.join(),
                    "an inertia dyadic needs 3 or 6 components",
                    format!("found {}", components.len()),
                    "write `(I11, I22, I33)` or `(I11, I22, I33, I12, I23, I31)`",
                ));
            }
            let semi = expect_semi(input, "the inertia", paren.span.close())?;
            return Ok(RigidItem::Inertia(Inertia::Dyadic {
                components,
                span: join(kw.span, semi.span),
            }));
        }
        let moment = parse_expr(input)?;
        expect_word(
            input,
            kw::about,
            "about",
            "the moment of inertia",
            "inertia J about a3;",
        )?;
        let axis = parse_name(input, "a basis vector after `about`")?;
        let semi = expect_semi(input, "the inertia", axis.span)?;
        Ok(RigidItem::Inertia(Inertia::About {
            moment,
            axis,
            span: join(kw.span, semi.span),
        }))
    } else if input.peek(kw::mass) {
        let kw: kw::mass = input.parse()?;
        let mass = parse_expr(input)?;
        let at = if input.peek(kw::at) {
            input.parse::<kw::at>()?;
            Some(parse_expr(input)?)
        } else {
            None
        };
        let last = at.as_ref().map_or_else(|| full_span(&mass), full_span);
        let semi = expect_semi(input, "the mass", last)?;
        Ok(RigidItem::Mass(RigidMass {
            mass,
            at,
            span: join(kw.span, semi.span),
        }))
    } else {
        Err(err_help(
            input.span(),
            "expected a rigid body item",
            format!("found {}", found(input)),
            "rigid body items are `inertia` and `mass`",
        ))
    }
}
