//! The model file: its grammar, its parser (syn `Parse` impls) and the whitelist that turns the
//! Rust expressions it contains into arena expressions.
//!
//! A model file is a sequence of items, each ending in `;`, in this order:
//!
//! ```text
//! states x1, x2, x3, x4;          // the strict-feedback chain, in order (n ≥ 2)
//! input u;                        // the control input
//! estimated wa, wb, wc, pa, pb, pc;   // parameters the identifier estimates
//! known ra, rb, Ps, a;            // constants the controller knows
//! gains rho1, rho2, rho3, rho4;   // one backstepping gain per state
//! fn sigm(z) = tanh(a * z / 2.0); // helpers: functions and definitions, any number, any order,
//! let g = sqrt(Ps - x3 * sigm(x4));   // each using only what is declared above it
//! dot x1 = x2;                    // one equation per state: dx1/dt = …
//! ```
//!
//! `estimated` and `known` may be empty lists (`known;`). Comments are Rust comments. The
//! expressions are Rust syntax, but only this subset is accepted: `+ - * /`, unary minus,
//! parentheses, numeric literals, declared names, and calls of `sqrt exp ln sin cos tanh`
//! (one argument), `powi(x, n)` with an integer literal `n`, and the model's own `fn` helpers.
//! The reference x1d and its derivatives are the implicit symbols `r0 … rn`; no declared name
//! may take those names. Every error carries `file:line:column` and a one-line reason.

use crate::expr::{Arena, Func, Guard, Id};
// Names hash fast with FxHash (as the arena's symbol names do); the maps keep insertion order,
// so the hasher changes no output.
type IndexMap<K, V> = indexmap::IndexMap<K, V, rustc_hash::FxBuildHasher>;
use proc_macro2::{Span, TokenStream, TokenTree};
use std::cell::RefCell;
use std::fmt;
use std::str::FromStr;
use syn::parse::{Parse, ParseStream};
use syn::punctuated::Punctuated;
use syn::spanned::Spanned;
use syn::{BinOp, Expr, Ident, Lit, Token, UnOp};

mod kw {
    syn::custom_keyword!(states);
    syn::custom_keyword!(input);
    syn::custom_keyword!(estimated);
    syn::custom_keyword!(known);
    syn::custom_keyword!(gains);
    syn::custom_keyword!(dot);
}

/// A position in a model file: line (1-based) and column (1-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Loc {
    pub line: usize,
    pub column: usize,
}

impl Loc {
    fn of(span: Span) -> Loc {
        let lc = span.start();
        Loc { line: lc.line, column: lc.column + 1 }
    }
}

/// A model-file error: where, and a one-line reason.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ModelError {
    pub file: String,
    pub loc: Loc,
    pub message: String,
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}:{}: {}", self.file, self.loc.line, self.loc.column, self.message)
    }
}

impl std::error::Error for ModelError {}

/// A declared name, where it was declared, and its `///` doc comment (units live there, e.g.
/// `/// [bar] load pressure`): it becomes the doc of the generated field.
#[derive(Clone, Debug)]
pub struct Decl {
    pub name: String,
    pub loc: Loc,
    pub doc: String,
}

/// One `dot x = expr;` equation.
#[derive(Clone, Debug)]
pub struct Equation {
    pub state: Decl,
    pub rhs: Expr,
}

/// A helper: `fn name(params) = body;` or `let name = body;` (no parameters).
#[derive(Clone, Debug)]
pub struct Helper {
    pub decl: Decl,
    pub params: Option<Vec<Decl>>,
    pub body: Expr,
}

/// The parsed model, before any symbolic work.
#[derive(Clone, Debug)]
pub struct Model {
    pub file: String,
    pub states: Vec<Decl>,
    pub input: Decl,
    pub estimated: Vec<Decl>,
    pub known: Vec<Decl>,
    pub gains: Vec<Decl>,
    pub helpers: Vec<Helper>,
    pub equations: Vec<Equation>,
    /// The fresh arena [`Model::infer_chain`] lowered the model into, when it kept the declared
    /// order: the nodes a later lowering into a fresh arena would build (see
    /// [`Model::take_lowered`]).
    lowered: Option<(Arena, Lowered)>,
}

/// The model lowered into an arena: symbols and one right-hand side per state.
#[derive(Clone, Debug)]
pub struct Lowered {
    pub states: Vec<Id>,
    pub input: Id,
    pub estimated: Vec<Id>,
    pub known: Vec<Id>,
    pub gains: Vec<Id>,
    /// r0 … rn: the reference and its n derivatives.
    pub reference: Vec<Id>,
    /// f_i(x, θ, u), in state order.
    pub rhs: Vec<Id>,
    /// Where each equation is, for errors found later.
    pub eq_locs: Vec<Loc>,
    /// The condition of every sqrt, ln and non-constant divisor the equations (and the helpers
    /// they use) are written with, in order of lowering: the simplified `rhs` may no longer
    /// hold the function (`powi(sqrt(x1), 2)` is x1), the law must still check it.
    pub guards: Vec<Guard>,
}

// ---------------------------------------------------------------------------------------------
// Syntax

/// A name in a declaration list with the doc comment written before it.
struct Named {
    ident: Ident,
    doc: String,
}

enum Item {
    States(Span, Vec<Named>),
    Input(Span, Vec<Named>),
    Estimated(Span, Vec<Named>),
    Known(Span, Vec<Named>),
    Gains(Span, Vec<Named>),
    Helper(Ident, Option<Vec<Ident>>, Expr),
    Dot(Ident, Expr),
}

struct File {
    items: Vec<Item>,
}

/// The text of the outer attributes at `input`, `///` doc comments only (any other attribute is
/// an error): each trimmed, joined by spaces, the whole trimmed.
///
/// The `#[doc = "…"]` the lexer makes of a `///` line is read from the tokens when its literal
/// is plain (quoted, no escape, no suffix: its value is its text): building syn's attribute,
/// which parses the literal twice, was most of the parser's time. From the first attribute that
/// is not such a line on, syn parses the rest (`Attribute::parse_outer`), with its errors.
fn outer_doc(input: ParseStream) -> syn::Result<String> {
    let mut text = String::new();
    let mut n = 0;
    while input.peek(Token![#]) {
        let plain = input.step(|c| {
            Ok(match plain_doc(*c) {
                Some((doc, rest)) => (Some(doc), rest),
                None => (None, *c),
            })
        })?;
        match plain {
            Some(doc) => {
                if n > 0 {
                    text.push(' ');
                }
                text.push_str(doc.strip_prefix('"').and_then(|d| d.strip_suffix('"')).unwrap_or("").trim());
                n += 1;
            }
            None => {
                let attrs = input.call(syn::Attribute::parse_outer)?;
                doc_text(&attrs, &mut text, n)?;
                break;
            }
        }
    }
    Ok(if text.trim().len() == text.len() { text } else { text.trim().to_string() })
}

/// `# [doc = "…"]` at `c` with a plain string literal (see [`outer_doc`]): the literal's text,
/// quotes included, and the cursor after the attribute.
fn plain_doc(c: syn::buffer::Cursor<'_>) -> Option<(String, syn::buffer::Cursor<'_>)> {
    let (pound, rest) = c.punct()?;
    let (inner, _, rest) = rest.group(proc_macro2::Delimiter::Bracket)?;
    let (path, inner) = inner.ident()?;
    let (eq, inner) = inner.punct()?;
    let (lit, inner) = inner.literal()?;
    if pound.as_char() != '#' || path != "doc" || eq.as_char() != '=' || !inner.eof() {
        return None;
    }
    let repr = lit.to_string();
    let body = repr.strip_prefix('"')?.strip_suffix('"')?;
    (!body.contains(['"', '\\', '\r'])).then_some((repr, rest))
}

/// Appends the text of doc attributes to `text`, which holds that of `before` others; any
/// other attribute is an error.
fn doc_text(attrs: &[syn::Attribute], text: &mut String, before: usize) -> syn::Result<()> {
    // The trimmed lines joined by spaces, built in place (no list of lines, no copy per line).
    for (i, a) in attrs.iter().enumerate() {
        let syn::Meta::NameValue(nv) = &a.meta else {
            return Err(syn::Error::new(a.span(), "attributes are not allowed: only `///` doc comments"));
        };
        if !nv.path.is_ident("doc") {
            return Err(syn::Error::new(a.span(), "attributes are not allowed: only `///` doc comments"));
        }
        match &nv.value {
            Expr::Lit(syn::ExprLit { lit: Lit::Str(t), .. }) => {
                if before + i > 0 {
                    text.push(' ');
                }
                text.push_str(t.value().trim());
            }
            _ => return Err(syn::Error::new(a.span(), "a doc comment must be plain text")),
        }
    }
    Ok(())
}

fn ident_list(input: ParseStream, item_doc: &str) -> syn::Result<Vec<Named>> {
    let mut names = Vec::new();
    while !input.peek(Token![;]) {
        let mut doc = outer_doc(input)?;
        if doc.is_empty() {
            doc = item_doc.to_string();
        }
        names.push(Named { ident: input.parse::<Ident>()?, doc });
        if input.peek(Token![;]) {
            break;
        }
        input.parse::<Token![,]>()?;
    }
    Ok(names)
}

impl Parse for Item {
    fn parse(input: ParseStream) -> syn::Result<Self> {
        // A doc comment before a one-name declaration (`/// [V] valve command` + `input u;`) is
        // that name's doc; before a list it is the default doc of every name in it.
        let doc = outer_doc(input)?;
        let la = input.lookahead1();
        let item = if la.peek(kw::states) {
            let k: kw::states = input.parse()?;
            Item::States(k.span, ident_list(input, &doc)?)
        } else if la.peek(kw::input) {
            let k: kw::input = input.parse()?;
            Item::Input(k.span, ident_list(input, &doc)?)
        } else if la.peek(kw::estimated) {
            let k: kw::estimated = input.parse()?;
            Item::Estimated(k.span, ident_list(input, &doc)?)
        } else if la.peek(kw::known) {
            let k: kw::known = input.parse()?;
            Item::Known(k.span, ident_list(input, &doc)?)
        } else if la.peek(kw::gains) {
            let k: kw::gains = input.parse()?;
            Item::Gains(k.span, ident_list(input, &doc)?)
        } else if la.peek(Token![fn]) {
            input.parse::<Token![fn]>()?;
            let name: Ident = input.parse()?;
            let content;
            syn::parenthesized!(content in input);
            let params: Punctuated<Ident, Token![,]> = Punctuated::parse_terminated(&content)?;
            input.parse::<Token![=]>()?;
            let body: Expr = input.parse()?;
            Item::Helper(name, Some(params.into_iter().collect()), body)
        } else if la.peek(Token![let]) {
            input.parse::<Token![let]>()?;
            let name: Ident = input.parse()?;
            input.parse::<Token![=]>()?;
            let body: Expr = input.parse()?;
            Item::Helper(name, None, body)
        } else if la.peek(kw::dot) {
            input.parse::<kw::dot>()?;
            let name: Ident = input.parse()?;
            input.parse::<Token![=]>()?;
            let rhs: Expr = input.parse()?;
            Item::Dot(name, rhs)
        } else {
            return Err(syn::Error::new(
                input.span(),
                "expected an item: `states`, `input`, `estimated`, `known`, `gains`, `fn`, `let` or `dot`",
            ));
        };
        input.parse::<Token![;]>()?;
        Ok(item)
    }
}

impl Parse for File {
    fn parse(input: ParseStream) -> syn::Result<Self> {
        let mut items = Vec::new();
        while !input.is_empty() {
            items.push(input.parse()?);
        }
        Ok(File { items })
    }
}

// ---------------------------------------------------------------------------------------------
// Declarations

/// Builtin functions and their arity.
fn builtin(name: &str) -> Option<(Option<Func>, usize)> {
    if name == "powi" {
        return Some((None, 2));
    }
    Func::from_name(name).filter(|f| *f != Func::Sech2).map(|f| (Some(f), 1))
}

/// Names a model may not declare: Rust keywords that syn accepts as identifiers, the prelude's
/// enum variants (`let Some = …` cannot shadow a tuple variant), and the items the emitter
/// generates beside the model's names (a field or local of that name would shadow or clash with
/// them).
const RESERVED: [&str; 39] = [
    "Some",
    "None",
    "Ok",
    "Err",
    "State",
    "Signals",
    "Source",
    "SOURCES",
    "STATE_SIGNALS",
    "SIGNAL_USES_INPUT",
    "BLOCKS",
    "REGRESSION_ERROR",
    "Params",
    "Known",
    "Gains",
    "Reference",
    "LawOutput",
    "INPUT",
    "law",
    "plant",
    "f64",
    "gen",
    "try",
    "async",
    "await",
    "dyn",
    "abstract",
    "become",
    "box",
    "do",
    "final",
    "macro",
    "override",
    "priv",
    "typeof",
    "unsized",
    "virtual",
    "yield",
    "union",
];

/// Whether `name` is one of [`RESERVED`]: a Rust keyword syn takes for an identifier, or an item
/// of the generated code.
pub(crate) fn is_reserved(name: &str) -> bool {
    RESERVED.contains(&name)
}

/// Deepest nesting of parentheses, calls and prefix operators (`-x`, `--x`) in a model
/// expression. syn parses and drops expressions recursively: at this limit a model still parses
/// and derives on a 2 MiB stack (Rust's default for a spawned thread, and a test's) in a debug
/// build; the bundled models nest at most 4 deep.
pub const MAX_NESTING: usize = 64;

/// Binary operators one expression may chain at one level of parentheses (`a + b + …`): syn
/// builds a chain as a left-deep tree and drops it recursively. Longer sums go in `let` helpers.
pub const MAX_CHAIN: usize = 4096;

/// Depth of an equation's lowered expression tree (helpers expanded): the derivation
/// differentiates recursively. `let g1 = sin(x1); let g2 = sin(g1); …` nests only through helpers.
pub const MAX_EXPR_DEPTH: usize = 256;

/// Measures the token nesting before syn sees it, so that input nested too deeply for syn's
/// recursion is an error at the token that crosses [`MAX_NESTING`] or [`MAX_CHAIN`] instead of
/// a stack overflow. Iterative: the token tree itself may be arbitrarily deep.
/// Returns the stream rebuilt from its top-level trees (taken by value, so nothing is copied).
fn prescan(tokens: TokenStream) -> Result<TokenStream, (Span, String)> {
    struct Level {
        iter: proc_macro2::token_stream::IntoIter,
        /// Nesting at the level's start; `depth` returns to it after each operand.
        base: usize,
        chain: usize,
        after_operand: bool,
    }
    let level =
        |tokens: TokenStream, base: usize| Level { iter: tokens.into_iter(), base, chain: 0, after_operand: false };
    let mut kept: Vec<TokenTree> = Vec::new();
    let mut stack = vec![level(tokens, 0)];
    let mut depth = 0usize;
    let deep = |what: &str| {
        format!(
            "{what} nests deeper than {MAX_NESTING} levels (parentheses, calls, prefix `-`): write it with `let` helpers"
        )
    };
    while let Some(top) = stack.last_mut() {
        let Some(tt) = top.iter.next() else {
            stack.pop();
            if let Some(outer) = stack.last_mut() {
                depth = outer.base;
                outer.after_operand = true;
            }
            continue;
        };
        let keep = stack.len() == 1;
        let top = stack.last_mut().expect("the level just read");
        match &tt {
            TokenTree::Group(g) => {
                depth += 1;
                if depth > MAX_NESTING {
                    return Err((g.span_open(), deep("this expression")));
                }
                top.after_operand = true;
                stack.push(level(g.stream(), depth));
            }
            TokenTree::Punct(p) => match p.as_char() {
                ';' | ',' | '=' => {
                    top.chain = 0;
                    top.after_operand = false;
                    depth = top.base;
                }
                _ if !top.after_operand => {
                    depth += 1;
                    if depth > MAX_NESTING {
                        return Err((p.span(), deep("this expression")));
                    }
                }
                c => {
                    top.chain += 1;
                    if top.chain > MAX_CHAIN {
                        return Err((
                            p.span(),
                            format!(
                                "`{c}`: more than {MAX_CHAIN} operators chained in one expression: split it into `let` helpers"
                            ),
                        ));
                    }
                    top.after_operand = false;
                    depth = top.base;
                }
            },
            _ => {
                top.after_operand = true;
                depth = top.base;
            }
        }
        if keep {
            kept.push(tt);
        }
    }
    Ok(kept.into_iter().collect())
}

/// The depth of each node's tree, children first (one forward pass: children precede parents).
fn node_depths(ar: &Arena) -> Vec<u32> {
    let mut d = vec![0u32; ar.len()];
    for i in 0..ar.len() {
        let kids = ar.operands(Id(i as u32));
        d[i] = 1 + kids.iter().map(|k| d[k.index()]).max().unwrap_or(0);
    }
    d
}

/// The first unbalanced bracket of `src`, outside comments and string literals: an unclosed
/// `(`, `[` or `{` (at the opening), a closing one with nothing open, or one that closes another
/// kind (at the closing). Lines and 1-based columns in characters, as [`Loc::of`].
fn delimiter_problem(src: &str) -> Option<(Loc, String)> {
    let mut open: Vec<(char, Loc)> = Vec::new();
    let (mut line, mut col) = (1usize, 0usize);
    let mut chars = src.chars().peekable();
    let mut block = 0usize;
    let mut in_str = false;
    let mut in_line_comment = false;
    while let Some(c) = chars.next() {
        if c == '\n' {
            line += 1;
            col = 0;
            in_line_comment = false;
            continue;
        }
        col += 1;
        let at = Loc { line, column: col };
        if in_line_comment {
            continue;
        }
        if in_str {
            match c {
                '\\' => {
                    if chars.peek().is_some_and(|&n| n != '\n') {
                        chars.next();
                        col += 1;
                    }
                }
                '"' => in_str = false,
                _ => {}
            }
            continue;
        }
        if block > 0 {
            match (c, chars.peek()) {
                ('*', Some('/')) => {
                    chars.next();
                    col += 1;
                    block -= 1;
                }
                ('/', Some('*')) => {
                    chars.next();
                    col += 1;
                    block += 1;
                }
                _ => {}
            }
            continue;
        }
        match (c, chars.peek()) {
            ('/', Some('/')) => in_line_comment = true,
            ('/', Some('*')) => {
                chars.next();
                col += 1;
                block += 1;
            }
            ('"', _) => in_str = true,
            ('(' | '[' | '{', _) => open.push((c, at)),
            (')' | ']' | '}', _) => {
                let want = match c {
                    ')' => '(',
                    ']' => '[',
                    _ => '{',
                };
                match open.pop() {
                    None => return Some((at, format!("unexpected `{c}`: no `{want}` is open here"))),
                    Some((o, oat)) if o != want => {
                        return Some((
                            at,
                            format!("`{c}` closes the `{o}` opened at line {}, column {}", oat.line, oat.column),
                        ));
                    }
                    Some(_) => {}
                }
            }
            _ => {}
        }
    }
    open.pop().map(|(o, at)| (at, format!("unclosed `{o}`: no matching close before the end of the file")))
}

const RESERVED_HINT: &str = "is reserved: r0 … rn name the reference x1d and its derivatives";

fn is_reference_name(name: &str) -> bool {
    name.strip_prefix('r').is_some_and(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
}

impl Model {
    /// Parses a model file's text. `file` is used in error messages only.
    pub fn parse(file: &str, src: &str) -> Result<Model, ModelError> {
        let err = |span: Span, message: String| ModelError { file: file.to_string(), loc: Loc::of(span), message };
        let tokens = TokenStream::from_str(src).map_err(|e| match delimiter_problem(src) {
            // The lexer's "cannot parse string into token stream" says nothing of the cause:
            // an unbalanced bracket is said as such, at the bracket.
            Some((loc, message)) => ModelError { file: file.to_string(), loc, message },
            None => err(e.span(), format!("not valid Rust tokens: {e}")),
        })?;
        let tokens = prescan(tokens).map_err(|(span, m)| err(span, m))?;
        let parsed: File = syn::parse2(tokens).map_err(|e| err(e.span(), e.to_string()))?;

        // Sections come in a fixed order; helpers and equations after them.
        const SECTIONS: [&str; 5] = ["states", "input", "estimated", "known", "gains"];
        let mut seen: Vec<Option<Vec<Decl>>> = vec![None; 5];
        let mut helpers = Vec::new();
        let mut equations: Vec<Equation> = Vec::new();
        let mut names: IndexMap<String, Loc> = IndexMap::default();
        let model_type = crate::type_name_of(file);
        let mut declare = |id: &Ident, doc: &str, what: &str| -> Result<Decl, ModelError> {
            let name = id.to_string();
            let loc = Loc::of(id.span());
            if is_reference_name(&name) {
                return Err(err(id.span(), format!("name `{name}` {RESERVED_HINT}")));
            }
            if name.starts_with("in_") {
                return Err(err(
                    id.span(),
                    format!("name `{name}`: the prefix `in_` is reserved for the generated functions' parameters"),
                ));
            }
            if name.starts_with("r#") {
                return Err(err(id.span(), format!("`{name}` is a raw identifier: write a plain name")));
            }
            if RESERVED.contains(&name.as_str()) {
                return Err(err(
                    id.span(),
                    format!(
                        "name `{name}` is reserved (a Rust keyword or an item of the generated code: {})",
                        RESERVED.join(", ")
                    ),
                ));
            }
            // The model's type is a unit struct: a field or local of its name would be read as
            // that struct in the generated patterns.
            if name == model_type {
                return Err(err(
                    id.span(),
                    format!("name `{name}` is the model's type, named after the file `{file}`: rename one of them"),
                ));
            }
            if builtin(&name).is_some() {
                return Err(err(id.span(), format!("{what} `{name}` shadows the builtin function `{name}`")));
            }
            if let Some(prev) = names.get(&name) {
                return Err(err(
                    id.span(),
                    format!("`{name}` is declared twice (first at line {}, column {})", prev.line, prev.column),
                ));
            }
            names.insert(name.clone(), loc);
            Ok(Decl { name, loc, doc: doc.to_string() })
        };
        let mut last_section: Option<usize> = None;
        let mut in_body = false;
        // Which sections the file has anywhere: one it lacks is missing, not out of order.
        let mut present = [false; 5];
        for item in &parsed.items {
            match item {
                Item::States(..) => present[0] = true,
                Item::Input(..) => present[1] = true,
                Item::Estimated(..) => present[2] = true,
                Item::Known(..) => present[3] = true,
                Item::Gains(..) => present[4] = true,
                _ => {}
            }
        }
        for item in parsed.items {
            let (k, span, list) = match item {
                Item::States(s, l) => (0, s, l),
                Item::Input(s, l) => (1, s, l),
                Item::Estimated(s, l) => (2, s, l),
                Item::Known(s, l) => (3, s, l),
                Item::Gains(s, l) => (4, s, l),
                Item::Helper(name, params, body) => {
                    if seen[4].is_none() {
                        return Err(err(name.span(), "helpers come after the `gains` declaration".into()));
                    }
                    if !equations.is_empty() {
                        return Err(err(name.span(), "helpers must come before the `dot` equations".into()));
                    }
                    in_body = true;
                    let decl = declare(&name, "", if params.is_some() { "function" } else { "definition" })?;
                    let params = match params {
                        None => None,
                        Some(ps) => {
                            let mut out: Vec<Decl> = Vec::new();
                            for p in ps {
                                let pname = p.to_string();
                                if out.iter().any(|d| d.name == pname) {
                                    return Err(err(p.span(), format!("parameter `{pname}` appears twice")));
                                }
                                out.push(Decl { name: pname, loc: Loc::of(p.span()), doc: String::new() });
                            }
                            Some(out)
                        }
                    };
                    helpers.push(Helper { decl, params, body });
                    continue;
                }
                Item::Dot(name, rhs) => {
                    if seen[4].is_none() {
                        return Err(err(name.span(), "equations come after the `gains` declaration".into()));
                    }
                    in_body = true;
                    let sname = name.to_string();
                    let states = seen[0].as_ref().map(|v| v.as_slice()).unwrap_or(&[]);
                    if !states.iter().any(|d| d.name == sname) {
                        return Err(err(name.span(), format!("`dot {sname}`: `{sname}` is not a declared state")));
                    }
                    if let Some(prev) = equations.iter().find(|e| e.state.name == sname) {
                        return Err(err(
                            name.span(),
                            format!("second equation for `{sname}` (first at line {})", prev.state.loc.line),
                        ));
                    }
                    equations.push(Equation {
                        state: Decl { name: sname, loc: Loc::of(name.span()), doc: String::new() },
                        rhs,
                    });
                    continue;
                }
            };
            if in_body || last_section.is_some_and(|l| l >= k) || (k > 0 && seen[k - 1].is_none()) {
                let first_missing = seen.iter().position(|s| s.is_none());
                let expected = first_missing.map(|i| SECTIONS[i]).unwrap_or("helpers or equations");
                // A section skipped, not misplaced: say it is missing (and how an empty one reads).
                if !in_body && seen[k].is_none() && first_missing.is_some_and(|i| i < k && !present[i]) {
                    let empty = if matches!(expected, "estimated" | "known") {
                        format!(" (a model without any writes `{expected};`)")
                    } else {
                        String::new()
                    };
                    return Err(err(
                        span,
                        format!(
                            "`{}` here, but `{expected}` is missing before it: every section is needed, in the order \
                             states, input, estimated, known, gains{empty}",
                            SECTIONS[k]
                        ),
                    ));
                }
                return Err(err(
                    span,
                    format!(
                        "`{}` is out of order here: expected `{expected}` (order: states, input, estimated, known, gains, helpers, equations)",
                        SECTIONS[k]
                    ),
                ));
            }
            last_section = Some(k);
            let what = ["state", "input", "estimated parameter", "known constant", "gain"][k];
            let mut decls = Vec::new();
            for n in &list {
                decls.push(declare(&n.ident, &n.doc, what)?);
            }
            match k {
                0 if decls.len() < 2 => {
                    return Err(err(
                        span,
                        format!("a strict-feedback chain needs at least 2 states, found {}", decls.len()),
                    ));
                }
                1 if decls.len() != 1 => {
                    return Err(err(span, format!("exactly one input is supported, found {}", decls.len())));
                }
                _ => {}
            }
            seen[k] = Some(decls);
        }
        let end = Loc { line: src.lines().count().max(1), column: 1 };
        let missing = |what: &str| ModelError {
            file: file.to_string(),
            loc: end,
            message: format!("missing `{what}` declaration"),
        };
        let [states, input, estimated, known, gains] = seen.try_into().map_err(|_| missing("states"))?;
        let states = states.ok_or_else(|| missing("states"))?;
        let input = input.ok_or_else(|| missing("input"))?.remove(0);
        let estimated = estimated.ok_or_else(|| missing("estimated"))?;
        let known = known.ok_or_else(|| missing("known"))?;
        let gains = gains.ok_or_else(|| missing("gains"))?;
        if gains.len() != states.len() {
            let g0 = gains.first().map(|g| g.loc).unwrap_or(end);
            return Err(ModelError {
                file: file.to_string(),
                loc: g0,
                message: format!("{} gains declared for {} states: one gain per state", gains.len(), states.len()),
            });
        }
        for s in &states {
            if !equations.iter().any(|e| e.state.name == s.name) {
                return Err(ModelError {
                    file: file.to_string(),
                    loc: s.loc,
                    message: format!("state `{}` has no equation `dot {} = …;`", s.name, s.name),
                });
            }
        }
        // Equations in state order.
        // Moved, not cloned: syn clones (and drops) an expression recursively.
        let mut ordered = Vec::new();
        for s in &states {
            if let Some(k) = equations.iter().position(|e| e.state.name == s.name) {
                ordered.push(equations.swap_remove(k));
            }
        }
        let mut model = Model {
            file: file.to_string(),
            states,
            input,
            estimated,
            known,
            gains,
            helpers,
            equations: ordered,
            lowered: None,
        };
        model.infer_chain()?;
        Ok(model)
    }

    /// Puts the states in chain order as the equations define it, so the order of the `states`
    /// line does not matter: the last state is the one whose equation uses the input, and each
    /// state before it is the only remaining one whose equation uses the state after it. Gain i
    /// stays paired with the i-th name of the `states` line. When the equations do not define a
    /// unique chain the declared order is kept, and the strict-feedback checks of
    /// [`crate::backstep::derive`] report what is wrong with it.
    fn infer_chain(&mut self) -> Result<(), ModelError> {
        let mut scratch = Arena::new();
        // A model that does not lower fails with its own error in `lower` later.
        let Ok(low) = self.lower(&mut scratch) else { return Ok(()) };
        let n = self.states.len();
        let uses = |i: usize, s: Id| scratch.depends_on(low.rhs[i], s);
        let mut left: Vec<usize> = (0..n).collect();
        let mut chain: Vec<usize> = Vec::with_capacity(n);
        let mut next = low.input;
        let mut next_name = self.input.name.clone();
        while !left.is_empty() {
            let hits: Vec<usize> = left.iter().copied().filter(|&i| uses(i, next)).collect();
            // In a strict-feedback chain the walk back from the input is unique in every
            // declaration order (only f_n uses u; of the rest only f_(i-1) uses x_i), so a walk
            // that stops here is a model that no order of its `states` line makes a chain: the
            // diagnosis is given here, the same whatever that order.
            let i = match hits[..] {
                [i] => i,
                // No equation uses the input: the checks in chain order say so at the last one.
                [] if chain.is_empty() => return Ok(()),
                [] => {
                    let mut left = left.clone();
                    left.sort_by_key(|&j| (self.equation_loc(j).line, self.equation_loc(j).column));
                    let names: Vec<String> = left.iter().map(|&j| format!("`{}`", self.states[j].name)).collect();
                    let which = match names.len() {
                        1 => format!("equation for {} has no term", names[0]),
                        _ => format!("none of the equations for {} has a term", names.join(", ")),
                    };
                    return Err(self.chain_error(
                        self.equation_loc(left[0]),
                        format!(
                            "{which} with the factor `{next_name}`: in a strict-feedback chain the equation of \
                             the state before `{next_name}` must contain it (dot x_i = … + x_(i+1)·b_i)"
                        ),
                    ));
                }
                _ => {
                    // In file order, so that the message does not depend on the `states` line.
                    let mut hits = hits;
                    hits.sort_by_key(|&j| (self.equation_loc(j).line, self.equation_loc(j).column));
                    let names: Vec<String> = hits.iter().map(|&j| format!("`{}`", self.states[j].name)).collect();
                    let at = self.equation_loc(hits[0]);
                    let what = if chain.is_empty() {
                        format!(
                            "the equations for {} each use the input `{next_name}`: in a strict-feedback chain only \
                             the last equation may",
                            names.join(", ")
                        )
                    } else {
                        let tail: Vec<&str> = chain.iter().rev().map(|&j| self.states[j].name.as_str()).collect();
                        format!(
                            "the equations for {} each use `{next_name}` (the chain ends {} → {}): in a \
                             strict-feedback chain only the equation of the state just before `{next_name}` may \
                             use it",
                            names.join(", "),
                            tail.join(" → "),
                            self.input.name
                        )
                    };
                    return Err(self.chain_error(at, what));
                }
            };
            chain.push(i);
            left.retain(|&j| j != i);
            next = low.states[i];
            next_name = self.states[i].name.clone();
        }
        chain.reverse();
        if chain.iter().enumerate().all(|(k, &i)| k == i) {
            self.lowered = Some((scratch, low));
            return Ok(());
        }
        self.states = chain.iter().map(|&i| self.states[i].clone()).collect();
        self.gains = chain.iter().map(|&i| self.gains[i].clone()).collect();
        let mut eqs: Vec<Option<Equation>> = std::mem::take(&mut self.equations).into_iter().map(Some).collect();
        self.equations = chain.iter().filter_map(|&i| eqs[i].take()).collect();
        Ok(())
    }

    /// The model lowered into a fresh arena, if parsing already did so (taken: a second call
    /// gives `None`); the same arena and ids as [`Model::lower`] into a fresh one.
    pub fn take_lowered(&mut self) -> Option<(Arena, Lowered)> {
        self.lowered.take()
    }

    /// Where the equation of the i-th declared state is (`dot name`).
    fn equation_loc(&self, i: usize) -> Loc {
        self.equations.get(i).map_or(self.states[i].loc, |e| e.state.loc)
    }

    fn chain_error(&self, loc: Loc, message: String) -> ModelError {
        ModelError { file: self.file.clone(), loc, message }
    }

    /// Estimated, known and `let` names in the order they first appear in the equations (chain
    /// order, left to right, `let`/`fn` helpers entered where they are used, a `let` after the
    /// names its body uses), then those never used. Symbols are registered and `let`s built in
    /// this order, so the derived law, hence every emitted operation and every rounding, does not
    /// depend on the order of the `estimated`, `known` and `let` lines.
    fn appearance_order(&self) -> Vec<String> {
        let seen = self.names_in_equations();
        let lets = self.helpers.iter().filter(|h| h.params.is_none()).map(|h| &h.decl);
        let named: IndexMap<&str, ()> =
            self.estimated.iter().chain(&self.known).chain(lets).map(|d| (d.name.as_str(), ())).collect();
        let mut out: IndexMap<String, ()> = IndexMap::default();
        for name in seen.keys() {
            if named.contains_key(name.as_str()) {
                out.insert(name.clone(), ());
            }
        }
        for d in named.keys() {
            if !out.contains_key(*d) {
                out.insert(d.to_string(), ());
            }
        }
        out.into_keys().collect()
    }

    /// Every name the equations read, through the helpers they use, in order of first
    /// appearance (a `let` after the names its body uses; `NAME#let`/`NAME#fn` mark helpers
    /// walked).
    fn names_in_equations(&self) -> IndexMap<String, ()> {
        // Iterative (a chain of `let`s may be thousands long): a task stack in place of the
        // recursion, tasks pushed in reverse so that they run left to right.
        enum Task<'e> {
            Walk(&'e Expr, std::rc::Rc<Vec<String>>),
            /// A `let` name, entered after the names its body uses.
            Enter(String),
        }
        let mut seen: IndexMap<String, ()> = IndexMap::default();
        let helpers: IndexMap<&str, &Helper> = self.helpers.iter().map(|h| (h.decl.name.as_str(), h)).collect();
        let none = std::rc::Rc::new(Vec::new());
        let mut tasks: Vec<Task> = self.equations.iter().rev().map(|e| Task::Walk(&e.rhs, none.clone())).collect();
        while let Some(t) = tasks.pop() {
            let (e, locals) = match t {
                Task::Enter(name) => {
                    seen.insert(name, ());
                    continue;
                }
                Task::Walk(e, locals) => (e, locals),
            };
            match e {
                Expr::Paren(p) => tasks.push(Task::Walk(&p.expr, locals)),
                Expr::Group(g) => tasks.push(Task::Walk(&g.expr, locals)),
                Expr::Unary(u) => tasks.push(Task::Walk(&u.expr, locals)),
                Expr::Binary(b) => {
                    tasks.push(Task::Walk(&b.right, locals.clone()));
                    tasks.push(Task::Walk(&b.left, locals));
                }
                Expr::Path(p) => {
                    let Some(id) = p.path.get_ident() else { continue };
                    let name = id.to_string();
                    if locals.contains(&name) || seen.contains_key(&name) {
                        continue;
                    }
                    match helpers.get(name.as_str()).filter(|h| h.params.is_none()) {
                        // Marked at once so that a second use before the body is done is not
                        // walked again; entered (in order) when the body is.
                        Some(h) if seen.insert(format!("{name}#let"), ()).is_none() => {
                            tasks.push(Task::Enter(name));
                            tasks.push(Task::Walk(&h.body, none.clone()));
                        }
                        Some(_) => {}
                        None => {
                            seen.insert(name, ());
                        }
                    }
                }
                Expr::Call(c) => {
                    // The body after the arguments. A body adds the same names whatever its
                    // arguments: walked once (helpers that call each other twice would
                    // otherwise be walked exponentially often).
                    if let Expr::Path(p) = &*c.func
                        && let Some(id) = p.path.get_ident()
                        && let Some(h) = helpers.get(id.to_string().as_str())
                        && seen.insert(format!("{id}#fn"), ()).is_none()
                    {
                        let ps: Vec<String> = h.params.iter().flatten().map(|d| d.name.clone()).collect();
                        tasks.push(Task::Walk(&h.body, std::rc::Rc::new(ps)));
                    }
                    for a in c.args.iter().rev() {
                        tasks.push(Task::Walk(a, locals.clone()));
                    }
                }
                _ => {}
            }
        }
        seen
    }

    /// Each estimated parameter or known constant that no equation reads (through any helper),
    /// located at its declaration: likely a typo or a leftover (an estimate of it would be
    /// reported as converged; a constant set in a scenario changes nothing). A warning, not an
    /// error: the law does not depend on it.
    pub fn unused_declarations(&self) -> Vec<ModelError> {
        let used = self.names_in_equations();
        self.estimated
            .iter()
            .map(|d| (d, "estimated parameter"))
            .chain(self.known.iter().map(|d| (d, "known constant")))
            .filter(|(d, _)| !used.contains_key(&d.name))
            .map(|(d, what)| ModelError {
                file: self.file.clone(),
                loc: d.loc,
                message: format!(
                    "{what} `{}` is declared but no equation reads it (directly or through a helper)",
                    d.name
                ),
            })
            .collect()
    }

    /// Order of the chain.
    pub fn order(&self) -> usize {
        self.states.len()
    }

    /// Registers the symbols (states in chain order, input, the estimated and known names in
    /// [`Model::appearance_order`], gains, r0…rn) and lowers each equation into the arena.
    /// `Lowered::estimated` and `Lowered::known` follow the declaration order of the model.
    pub fn lower(&self, ar: &mut Arena) -> Result<Lowered, ModelError> {
        let syms = |ar: &mut Arena, ds: &[Decl]| ds.iter().map(|d| ar.sym(&d.name)).collect::<Vec<_>>();
        let states = syms(ar, &self.states);
        let input = ar.sym(&self.input.name);
        let order = self.appearance_order();
        for name in &order {
            if self.estimated.iter().chain(&self.known).any(|d| &d.name == name) {
                ar.sym(name);
            }
        }
        let estimated = syms(ar, &self.estimated);
        let known = syms(ar, &self.known);
        let gains = syms(ar, &self.gains);
        let reference = (0..=self.order()).map(|k| ar.sym(&format!("r{k}"))).collect();

        let mut scope = Scope::new(&self.file);
        // The gains are the controller's design: the plant's equations cannot use them (the
        // emitted plant, its Jacobian and regressors take no gains).
        // Their symbols are registered above: the ids found there, not looked up again.
        let decls = self.states.iter().chain([&self.input]).chain(&self.estimated).chain(&self.known);
        for (d, &id) in decls.zip(states.iter().chain([&input]).chain(&estimated).chain(&known)) {
            scope.globals.insert(d.name.clone(), id);
        }
        scope.gains = self.gains.iter().map(|d| d.name.clone()).collect();
        // Each helper body is checked (names, arity) where it is declared, in a scratch arena
        // that sees only what is declared above it: parameters and `let` names are fresh
        // symbols there (`z#param`, no model symbol can be named so), so nothing is evaluated
        // at a dummy value. One checker grows with the helpers (linear in their number).
        let mut scratch = Arena::new();
        let mut checker = Scope::new(&self.file);
        checker.gains = scope.gains.clone();
        for name in scope.globals.keys() {
            checker.globals.insert(name.clone(), scratch.sym(name));
        }
        for h in &self.helpers {
            match &h.params {
                Some(ps) => {
                    let locals: IndexMap<String, Id> =
                        ps.iter().map(|p| (p.name.clone(), scratch.sym(&format!("{}#param", p.name)))).collect();
                    checker.lower(&mut scratch, &h.body, &locals, 0)?;
                    let entry = (ps.iter().map(|p| p.name.clone()).collect::<Vec<_>>(), &h.body);
                    checker.fns.insert(h.decl.name.clone(), entry.clone());
                    scope.fns.insert(h.decl.name.clone(), entry);
                }
                None => {
                    // Built below in order of first use (appearance_order): the arena then
                    // grows in equation order whatever the order of the `let` lines.
                    checker.lower(&mut scratch, &h.body, &IndexMap::default(), 0)?;
                    checker.globals.insert(h.decl.name.clone(), scratch.sym(&h.decl.name));
                    scope.lets.insert(h.decl.name.clone(), &h.body);
                }
            }
        }
        for name in &order {
            if let Some(body) = scope.lets.get(name) {
                let id = scope.lower(ar, body, &IndexMap::default(), 0)?;
                scope.built.borrow_mut().insert(name.clone(), id);
            }
        }
        let mut rhs = Vec::new();
        let mut eq_locs = Vec::new();
        for e in &self.equations {
            rhs.push(scope.lower(ar, &e.rhs, &IndexMap::default(), 0)?);
            eq_locs.push(e.state.loc);
        }
        if let Some(e) = ar.take_error() {
            return Err(ModelError { file: self.file.clone(), loc: Loc::default(), message: e.to_string() });
        }
        let depths = node_depths(ar);
        for (i, e) in self.equations.iter().enumerate() {
            let d = depths[rhs[i].index()] as usize;
            if d > MAX_EXPR_DEPTH {
                return Err(ModelError {
                    file: self.file.clone(),
                    loc: e.state.loc,
                    message: format!(
                        "`dot {}`: the expression, helpers expanded, nests {d} deep, beyond the limit {MAX_EXPR_DEPTH}",
                        e.state.name
                    ),
                });
            }
        }
        let guards = scope.guards.into_inner().into_keys().collect();
        Ok(Lowered { states, input, estimated, known, gains, reference, rhs, eq_locs, guards })
    }
}

// ---------------------------------------------------------------------------------------------
// The whitelist: syn expression → arena

struct Scope<'a> {
    file: &'a str,
    globals: IndexMap<String, Id>,
    fns: IndexMap<String, (Vec<String>, &'a Expr)>,
    /// `let` definitions, lowered at their first use and then shared.
    lets: IndexMap<String, &'a Expr>,
    built: RefCell<IndexMap<String, Id>>,
    /// `fn` calls already expanded, by name and argument ids: a body lowered with the same
    /// arguments gives the same node, so helpers that call each other twice (`f2(z) =
    /// f1(f1(z))`, …) expand in time linear in the arena, not exponential in the nesting.
    calls: RefCell<IndexMap<(String, Vec<Id>), Id>>,
    /// See [`Lowered::guards`].
    guards: RefCell<IndexMap<Guard, ()>>,
    /// The backstepping gains: declared, but the controller's, so an equation cannot use them.
    gains: Vec<String>,
}

const MAX_INLINE_DEPTH: usize = 32;

/// Chains of at most this many operators are built pairwise, left to right (the bundled
/// models' arenas, hence their snapshots, were built so); longer ones by one constructor call.
const SHORT_CHAIN: usize = 16;

/// [`Arena::size`] (nodes and their operands) a model may lower to (the paper's model: 57
/// nodes). Helpers that call each other can describe expressions exponentially larger than
/// their text (`f1(z) = sin(z) + z; f2(z) = f1(f1(z)); …`); past this the model is refused at
/// the call that crossed it.
pub const MAX_LOWERED_SIZE: usize = 1_000_000;

impl<'a> Scope<'a> {
    fn new(file: &'a str) -> Scope<'a> {
        Scope {
            file,
            globals: IndexMap::default(),
            fns: IndexMap::default(),
            lets: IndexMap::default(),
            built: RefCell::new(IndexMap::default()),
            calls: RefCell::new(IndexMap::default()),
            guards: RefCell::new(IndexMap::default()),
            gains: Vec::new(),
        }
    }

    fn err(&self, span: Span, message: impl Into<String>) -> ModelError {
        ModelError { file: self.file.to_string(), loc: Loc::of(span), message: message.into() }
    }

    fn guard(&self, g: Guard) {
        self.guards.borrow_mut().insert(g, ());
    }

    fn lower(&self, ar: &mut Arena, e: &Expr, locals: &IndexMap<String, Id>, depth: usize) -> Result<Id, ModelError> {
        let id = self.lower_inner(ar, e, locals, depth)?;
        if ar.size() > MAX_LOWERED_SIZE {
            return Err(self.err(
                e.span(),
                format!(
                    "the model expands beyond {MAX_LOWERED_SIZE} expression nodes and operands here (helpers using helpers?)"
                ),
            ));
        }
        // Constant folding that overflowed is reported at the innermost expression that did it.
        match ar.take_error() {
            Some(err) => Err(self.err(e.span(), err.to_string())),
            None => Ok(id),
        }
    }

    fn lower_inner(
        &self,
        ar: &mut Arena,
        e: &Expr,
        locals: &IndexMap<String, Id>,
        depth: usize,
    ) -> Result<Id, ModelError> {
        match e {
            Expr::Paren(p) => self.lower(ar, &p.expr, locals, depth),
            Expr::Group(g) => self.lower(ar, &g.expr, locals, depth),
            Expr::Lit(l) => match &l.lit {
                Lit::Float(f) => {
                    if !f.suffix().is_empty() {
                        return Err(self.err(f.span(), format!("number `{f}` has a type suffix: write a plain number")));
                    }
                    let v = f.base10_parse::<f64>().map_err(|_| self.err(f.span(), "invalid number"))?;
                    if !v.is_finite() {
                        return Err(
                            self.err(f.span(), format!("number `{f}` is not a finite number (beyond f64 range)"))
                        );
                    }
                    Ok(ar.num(v))
                }
                Lit::Int(i) => {
                    if !i.suffix().is_empty() {
                        return Err(self.err(i.span(), format!("number `{i}` has a type suffix: write a plain number")));
                    }
                    i.base10_parse::<f64>().map(|v| ar.num(v)).map_err(|_| self.err(i.span(), "invalid number"))
                }
                other => Err(self.err(other.span(), "only numeric literals are allowed")),
            },
            Expr::Path(p) => {
                let Some(id) = p.path.get_ident() else {
                    return Err(self.err(p.span(), "paths are not allowed: use a declared name"));
                };
                let name = id.to_string();
                if let Some(&v) = locals.get(&name) {
                    return Ok(v);
                }
                if let Some(&v) = self.globals.get(&name) {
                    return Ok(v);
                }
                if let Some(body) = self.lets.get(&name) {
                    if let Some(&v) = self.built.borrow().get(&name) {
                        return Ok(v);
                    }
                    let v = self.lower(ar, body, &IndexMap::default(), depth + 1)?;
                    self.built.borrow_mut().insert(name, v);
                    return Ok(v);
                }
                if self.fns.contains_key(&name) || builtin(&name).is_some() {
                    return Err(self.err(id.span(), format!("`{name}` is a function: call it as `{name}(…)`")));
                }
                if is_reference_name(&name) {
                    return Err(self.err(id.span(), format!("`{name}` {RESERVED_HINT}; the model cannot use it")));
                }
                if self.gains.contains(&name) {
                    return Err(self.err(
                        id.span(),
                        format!(
                            "`{name}` is a backstepping gain (declared in `gains`): gains belong to the controller, \
                             the plant's equations and helpers cannot use them (declare a `known` constant instead)"
                        ),
                    ));
                }
                Err(self.err(id.span(), format!("unknown name `{name}` (not declared above this point)")))
            }
            Expr::Unary(u) => match u.op {
                UnOp::Neg(_) => {
                    let x = self.lower(ar, &u.expr, locals, depth)?;
                    Ok(ar.neg(x))
                }
                UnOp::Deref(t) => {
                    Err(self.err(t.span, "`*` with no left operand is a dereference in Rust (a doubled `* *`?)"))
                }
                UnOp::Not(t) => Err(self.err(t.span, "`!` is not allowed")),
                _ => Err(self.err(u.span(), "unsupported unary operator")),
            },
            Expr::Binary(b) => {
                let op_span = b.op.span();
                match b.op {
                    BinOp::Add(_) | BinOp::Sub(_) | BinOp::Mul(_) | BinOp::Div(_) => {}
                    BinOp::BitXor(_) => {
                        return Err(self.err(op_span, "`^` is XOR in Rust, not a power: write powi(x, n)"));
                    }
                    _ => return Err(self.err(op_span, "operator not allowed: only + - * / and unary -")),
                };
                let additive = |op: &BinOp| matches!(op, BinOp::Add(_) | BinOp::Sub(_));
                let multiplicative = |op: &BinOp| matches!(op, BinOp::Mul(_) | BinOp::Div(_));
                let same = |op: &BinOp| if additive(&b.op) { additive(op) } else { multiplicative(op) };
                // A chain `a + b − c + …` (or `a · b / c · …`) is a left-deep tree: walked
                // along its spine, not recursively, and built by one constructor call when it is
                // long (pairwise, a sum of n distinct terms would build n sums of 1…n terms).
                let mut spine: Vec<&syn::ExprBinary> = Vec::new();
                let mut leftmost: &Expr = e;
                while let Expr::Binary(bb) = leftmost {
                    if !same(&bb.op) {
                        break;
                    }
                    spine.push(bb);
                    leftmost = &bb.left;
                }
                let divisor = |ar: &mut Arena, bb: &syn::ExprBinary, y: Id| -> Result<(), ModelError> {
                    if matches!(bb.op, BinOp::Div(_)) {
                        if ar.is_zero(y) {
                            return Err(self.err(bb.op.span(), "division by the constant zero"));
                        }
                        if ar.as_const(y).is_none() {
                            self.guard(Guard::NonZero(y));
                        }
                    }
                    Ok(())
                };
                if spine.len() <= SHORT_CHAIN {
                    // Pairwise, as the law's snapshots were built.
                    let mut acc = self.lower(ar, leftmost, locals, depth)?;
                    for bb in spine.iter().rev() {
                        let y = self.lower(ar, &bb.right, locals, depth)?;
                        divisor(ar, bb, y)?;
                        let f: fn(&mut Arena, Id, Id) -> Id = match bb.op {
                            BinOp::Add(_) => |ar, x, y| ar.add(&[x, y]),
                            BinOp::Sub(_) => |ar, x, y| ar.sub(x, y),
                            BinOp::Mul(_) => |ar, x, y| ar.mul(&[x, y]),
                            _ => |ar, x, y| ar.div(x, y),
                        };
                        acc = f(ar, acc, y);
                    }
                    return Ok(acc);
                }
                let mut parts = vec![self.lower(ar, leftmost, locals, depth)?];
                for bb in spine.iter().rev() {
                    let y = self.lower(ar, &bb.right, locals, depth)?;
                    divisor(ar, bb, y)?;
                    parts.push(match bb.op {
                        BinOp::Sub(_) => ar.neg(y),
                        BinOp::Div(_) => ar.pow(y, -1),
                        _ => y,
                    });
                }
                Ok(if additive(&b.op) { ar.add(&parts) } else { ar.mul(&parts) })
            }
            Expr::Call(c) => {
                let Expr::Path(p) = &*c.func else {
                    return Err(self.err(c.func.span(), "only calls of named functions are allowed"));
                };
                let Some(fid) = p.path.get_ident() else {
                    return Err(self.err(p.span(), "paths are not allowed: call a builtin or a model `fn`"));
                };
                let name = fid.to_string();
                let nargs = c.args.len();
                if let Some((params, body)) = self.fns.get(&name) {
                    if nargs != params.len() {
                        return Err(
                            self.err(fid.span(), format!("`{name}` takes {} argument(s), {nargs} given", params.len()))
                        );
                    }
                    if depth >= MAX_INLINE_DEPTH {
                        return Err(self.err(fid.span(), format!("`{name}`: helper calls nest too deeply")));
                    }
                    let mut inner = IndexMap::default();
                    for (pn, a) in params.iter().zip(&c.args) {
                        inner.insert(pn.clone(), self.lower(ar, a, locals, depth)?);
                    }
                    let key = (name, inner.values().copied().collect::<Vec<Id>>());
                    if let Some(&v) = self.calls.borrow().get(&key) {
                        return Ok(v);
                    }
                    let v = self.lower(ar, body, &inner, depth + 1)?;
                    self.calls.borrow_mut().insert(key, v);
                    return Ok(v);
                }
                let Some((func, arity)) = builtin(&name) else {
                    let known: Vec<&str> =
                        Func::ALL.iter().filter(|f| **f != Func::Sech2).map(|f| f.table().name).collect();
                    return Err(self.err(
                        fid.span(),
                        format!("unknown function `{name}` (builtins: {}, powi; or a model `fn`)", known.join(", ")),
                    ));
                };
                if nargs != arity {
                    return Err(self.err(fid.span(), format!("`{name}` takes {arity} argument(s), {nargs} given")));
                }
                let x = self.lower(ar, &c.args[0], locals, depth)?;
                match func {
                    Some(f) => {
                        if let Some(v) = ar.as_const(x) {
                            let r = (f.table().eval)(v);
                            if !r.is_finite() {
                                return Err(self.err(c.args[0].span(), format!("`{name}({v})` is not a finite number")));
                            }
                        }
                        match f {
                            Func::Sqrt if ar.as_const(x).is_none() => self.guard(Guard::NonNeg(x)),
                            Func::Ln if ar.as_const(x).is_none() => self.guard(Guard::Pos(x)),
                            _ => {}
                        }
                        Ok(ar.call(f, x))
                    }
                    None => {
                        let n = int_literal(&c.args[1]).ok_or_else(|| {
                            self.err(
                                c.args[1].span(),
                                "the exponent of powi must be an integer literal (e.g. powi(x, 3) or powi(x, -2))",
                            )
                        })?;
                        if n < 0 && ar.as_const(x).is_none() {
                            self.guard(Guard::NonZero(x));
                        }
                        Ok(ar.pow(x, n))
                    }
                }
            }
            Expr::MethodCall(m) => {
                Err(self.err(m.method.span(), format!("method calls are not allowed: write `{}(x)`", m.method)))
            }
            Expr::Assign(a) => Err(self.err(a.eq_token.span, "`=` inside an expression is an assignment: not allowed")),
            other => Err(self
                .err(other.span(), format!("this syntax is not allowed in a model expression ({})", expr_kind(other)))),
        }
    }
}

fn int_literal(e: &Expr) -> Option<i32> {
    match e {
        Expr::Lit(l) => match &l.lit {
            Lit::Int(i) if i.suffix().is_empty() => i.base10_parse::<i32>().ok(),
            _ => None,
        },
        Expr::Unary(u) if matches!(u.op, UnOp::Neg(_)) => int_literal(&u.expr).map(|n| -n),
        Expr::Paren(p) => int_literal(&p.expr),
        _ => None,
    }
}

fn expr_kind(e: &Expr) -> &'static str {
    match e {
        Expr::Array(_) => "array",
        Expr::Block(_) => "block",
        Expr::Cast(_) => "cast",
        Expr::Closure(_) => "closure",
        Expr::Field(_) => "field access",
        Expr::If(_) => "if",
        Expr::Index(_) => "indexing",
        Expr::Macro(_) => "macro",
        Expr::Match(_) => "match",
        Expr::Range(_) => "range",
        Expr::Reference(_) => "reference",
        Expr::Tuple(_) => "tuple",
        _ => "unsupported expression",
    }
}
