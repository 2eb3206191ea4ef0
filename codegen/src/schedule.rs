//! From output expressions to an ordered straight-line program of single operations.
//!
//! Only nodes reachable from the outputs are scheduled (a depth-first walk from the outputs, in
//! output order, so the program is deterministic and dead nodes never appear). Each node is
//! computed once (hash-consing already merged equal subexpressions); on top of that:
//! - a product reuses the largest already-computed product whose factors it contains, and a sum
//!   the largest already-computed sum whose terms it contains;
//! - a divisor used by two or more products is inverted once and multiplied (shared
//!   reciprocals); a divisor used once is divided by directly;
//! - signs fold into subtraction, and `−(a − b)` is emitted as `b − a`;
//! - a set of ≥ 3 factors shared by two products is computed once, first;
//! - operand trees combine the earliest-ready operands first ([`latency`] estimates when each
//!   value is ready), parameter-only factors joining the earliest varying one, so late values
//!   (after exp, sqrt, divisions) enter near the root;
//! - around a live sqrt(z), one division 1/z runs beside the sqrt: z⁻ᵐ = (1/z)ᵐ and
//!   sqrt(z)⁻¹ = sqrt(z)·(1/z);
//! - tanh(z) and sech²(z) share E = exp(−|2z|) and 1/(1 + E); sech²'s factor 4 joins the
//!   constant of the product it is in.
//!
//! The op counts of `codegen stats` are counted here, on exactly what is emitted.

use crate::expr::{Arena, Func, Id, Node};
// Ids and sets of them hash fast and need no protection from adversarial keys: FxHash.
type IndexMap<K, V> = indexmap::IndexMap<K, V, rustc_hash::FxBuildHasher>;
use rustc_hash::{FxHashMap as HashMap, FxHashSet as HashSet};

/// An operand: a temporary, a model symbol (by symbol index), or a literal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Operand {
    Temp(u32),
    Sym(u32),
    Const(f64),
}

/// One operation; each arithmetic variant is one operation in the counts.
#[derive(Clone, Debug, PartialEq)]
pub enum Op {
    Add(Operand, Operand),
    Sub(Operand, Operand),
    Mul(Operand, Operand),
    Div(Operand, Operand),
    Neg(Operand),
    /// `f(z)` for sqrt and the transcendental functions (sech² is lowered to cosh, ·, /).
    Call(Func, Operand),
    /// `|z|`.
    Abs(Operand),
    /// `|a|` with the sign of `b`.
    CopySign(Operand, Operand),
    /// `z >= 0` (strict: `z > 0`), for domain checks.
    NonNeg(Operand, bool),
    /// `a && b` on two booleans.
    And(Operand, Operand),
}

/// `let t{dst} = op;`
#[derive(Clone, Debug, PartialEq)]
pub struct Instr {
    pub dst: u32,
    pub op: Op,
}

/// A scheduled program.
#[derive(Clone, Debug, Default)]
pub struct Program {
    pub instrs: Vec<Instr>,
    /// Output name → its operand.
    pub outputs: Vec<(String, Operand)>,
    /// The boolean domain flag (all sqrt arguments ≥ 0, ln arguments > 0), if the program has any.
    pub domain: Option<Operand>,
    /// Temp numbers that are outputs get the output's name when emitted.
    pub names: IndexMap<u32, String>,
}

/// Operation counts of a program.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    /// Arithmetic operations, negations and comparisons (function calls not included).
    pub ops: usize,
    pub divisions: usize,
    pub sqrt: usize,
    pub transcendental: usize,
    /// Estimated latency of the longest dependency chain from the inputs to an output, in
    /// cycles of [`latency`]'s model. Not a timing (criterion measures those): a way to compare
    /// two schedules of the same law, since an evaluation that cannot overlap with the next one
    /// takes about this long however few its operations are.
    pub critical_path: u32,
}

/// Latency model in cycles (typical of current x86-64 cores; a libm `exp`/`ln`/`sin` call
/// counted as 40), used to order operand trees and to report [`Stats::critical_path`].
pub fn latency(op: &Op) -> u32 {
    match op {
        Op::Add(..) | Op::Sub(..) | Op::Mul(..) => 4,
        Op::Div(..) => 14,
        Op::And(..) | Op::CopySign(..) | Op::Neg(..) | Op::Abs(..) | Op::NonNeg(..) => 1,
        Op::Call(Func::Sqrt, _) => 18,
        Op::Call(..) => 40,
    }
}

/// The operands an operation reads.
pub fn operands(op: &Op) -> Vec<Operand> {
    let (xs, n) = args(op);
    xs[..n].to_vec()
}

/// [`operands`] without allocating (every instruction of every schedule asks): the first `n`.
fn args(op: &Op) -> ([Operand; 2], usize) {
    match op {
        Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) | Op::Div(a, b) | Op::CopySign(a, b) | Op::And(a, b) => {
            ([*a, *b], 2)
        }
        Op::Neg(a) | Op::Call(_, a) | Op::Abs(a) | Op::NonNeg(a, _) => ([*a, *a], 1),
    }
}

/// The latest of `ready` over the temps among `op`'s operands (0 for symbols and literals).
fn start_of(op: &Op, ready: &[u32]) -> u32 {
    let (xs, n) = args(op);
    xs[..n]
        .iter()
        .map(|o| match *o {
            Operand::Temp(k) => ready.get(k as usize).copied().unwrap_or(0),
            _ => 0,
        })
        .max()
        .unwrap_or(0)
}

/// Operations one core issues per cycle in [`Stats::cost`] (two floating-point pipes busy).
pub const OPS_PER_CYCLE: u32 = 2;

impl Stats {
    /// Estimated cycles of one evaluation: its critical path, or its operations issued at
    /// [`OPS_PER_CYCLE`] when those take longer. Used to choose between derivations.
    pub fn cost(&self) -> u32 {
        self.critical_path.max((self.ops as u32).div_ceil(OPS_PER_CYCLE))
    }
}

impl Program {
    pub fn stats(&self) -> Stats {
        let mut s = Stats::default();
        for i in &self.instrs {
            match &i.op {
                Op::Add(..)
                | Op::Sub(..)
                | Op::Mul(..)
                | Op::Neg(..)
                | Op::NonNeg(..)
                | Op::And(..)
                | Op::Abs(..)
                | Op::CopySign(..) => s.ops += 1,
                Op::Div(..) => {
                    s.ops += 1;
                    s.divisions += 1;
                }
                Op::Call(Func::Sqrt, _) => s.sqrt += 1,
                Op::Call(..) => s.transcendental += 1,
            }
        }
        // Completion time by temp number (temps are numbered densely from 0).
        let mut done: Vec<u32> = Vec::with_capacity(self.instrs.len());
        for i in &self.instrs {
            let t = start_of(&i.op, &done) + latency(&i.op);
            let k = i.dst as usize;
            if done.len() <= k {
                done.resize(k + 1, 0);
            }
            done[k] = t;
            s.critical_path = s.critical_path.max(t);
        }
        s
    }

    /// Runs the program (for tests: the schedule must compute what the arena says).
    pub fn run(&self, symbols: &[f64]) -> Vec<(String, f64)> {
        let mut t: IndexMap<u32, f64> = IndexMap::default();
        let val = |t: &IndexMap<u32, f64>, o: &Operand| match *o {
            Operand::Temp(k) => t.get(&k).copied().unwrap_or(f64::NAN),
            Operand::Sym(k) => symbols.get(k as usize).copied().unwrap_or(f64::NAN),
            Operand::Const(c) => c,
        };
        for i in &self.instrs {
            let v = match &i.op {
                Op::Add(a, b) => val(&t, a) + val(&t, b),
                Op::Sub(a, b) => val(&t, a) - val(&t, b),
                Op::Mul(a, b) => val(&t, a) * val(&t, b),
                Op::Div(a, b) => val(&t, a) / val(&t, b),
                Op::Neg(a) => -val(&t, a),
                Op::Call(f, a) => (f.table().eval)(val(&t, a)),
                Op::Abs(a) => val(&t, a).abs(),
                Op::CopySign(a, b) => val(&t, a).copysign(val(&t, b)),
                Op::NonNeg(a, strict) => {
                    let x = val(&t, a);
                    f64::from(u8::from(if *strict { x > 0.0 } else { x >= 0.0 }))
                }
                Op::And(a, b) => f64::from(u8::from(val(&t, a) != 0.0 && val(&t, b) != 0.0)),
            };
            t.insert(i.dst, v);
        }
        self.outputs.iter().map(|(n, o)| (n.clone(), val(&t, o))).collect()
    }
}

/// A sorted list of ids (a factor or term set), kept inline up to [`Key::INLINE`] ids: most
/// hold one to a few, and the scheduler builds one per operand and partial result.
#[derive(Clone)]
struct Key {
    len: usize,
    inline: [Id; Key::INLINE],
    /// The ids past `INLINE` (then all of them).
    heap: Vec<Id>,
}

impl Key {
    const INLINE: usize = 6;

    fn empty() -> Key {
        Key { len: 0, inline: [Id(0); Key::INLINE], heap: Vec::new() }
    }

    fn one(id: Id) -> Key {
        let mut k = Key::empty();
        k.len = 1;
        k.inline[0] = id;
        k
    }

    /// The sorted concatenation of `a` and `b` (a multiset union): both are sorted (every key
    /// is), so a merge, not a sort.
    fn union(a: &[Id], b: &[Id]) -> Key {
        debug_assert!(a.is_sorted() && b.is_sorted());
        let mut k = Key::empty();
        k.len = a.len() + b.len();
        if k.len <= Key::INLINE {
            let (mut i, mut j) = (0, 0);
            for slot in &mut k.inline[..k.len] {
                *slot = if j == b.len() || (i < a.len() && a[i] <= b[j]) {
                    i += 1;
                    a[i - 1]
                } else {
                    j += 1;
                    b[j - 1]
                };
            }
        } else {
            k.heap.reserve_exact(k.len);
            let (mut i, mut j) = (0, 0);
            while i < a.len() && j < b.len() {
                if a[i] <= b[j] {
                    k.heap.push(a[i]);
                    i += 1;
                } else {
                    k.heap.push(b[j]);
                    j += 1;
                }
            }
            k.heap.extend_from_slice(&a[i..]);
            k.heap.extend_from_slice(&b[j..]);
        }
        debug_assert!(k.is_sorted());
        k
    }

    /// `xs` as it is (not sorted again).
    fn copy_of(xs: &[Id]) -> Key {
        let mut k = Key::empty();
        k.len = xs.len();
        if k.len <= Key::INLINE {
            k.inline[..k.len].copy_from_slice(xs);
        } else {
            k.heap.extend_from_slice(xs);
        }
        k
    }
}

impl std::ops::Deref for Key {
    type Target = [Id];
    fn deref(&self) -> &[Id] {
        if self.len <= Key::INLINE { &self.inline[..self.len] } else { &self.heap }
    }
}

/// Computed products or sums by their factor/term lists, in order of computation, with an
/// index by multiset signature (the first entry of each list), postings (element → entries
/// holding it), so that lookups, subset and pair searches do not scan every entry.
#[derive(Default)]
struct SetTable {
    /// (start and end in `items` of the list, operand).
    entries: Vec<(u32, u32, Operand)>,
    /// The lists of all entries, one after another (no list allocated per entry).
    items: Vec<Id>,
    /// Signature → the first entry with it; entries of the same signature but another list
    /// (a collision) follow through `next_same`. Keyed by the signature, not the list, so that
    /// no list is cloned or hashed again.
    index: HashMap<u64, usize>,
    next_same: Vec<usize>,
    postings: Lists,
    /// Entries by their largest element (a subset of a list has its largest element in it).
    by_max: Lists,
    /// [`signature`] of each entry.
    sigs: Vec<u64>,
}

/// Entry numbers by key, in push order, in one flat list of links: the heads stored densely by
/// key id (a lookup is an index, not a hash) and no list allocated per key.
#[derive(Default)]
struct Lists {
    /// Key id → (first link, last link, length); length 0 for a key without entries.
    heads: Vec<(u32, u32, u32)>,
    /// (entry, next link or `u32::MAX`).
    links: Vec<(u32, u32)>,
}

impl Lists {
    /// Empties the lists, with room for the heads of the keys below `keys` (set as they are
    /// pushed: most keys never are) and for `links` links; the storage is kept.
    fn reset(&mut self, keys: usize, links: usize) {
        emptied(&mut self.heads, keys);
        emptied(&mut self.links, links);
    }

    // Inlined: called for every element of every table entry, and mostly a few stores.
    #[inline]
    fn push(&mut self, key: Id, k: usize) {
        let at = self.links.len() as u32;
        self.links.push((k as u32, u32::MAX));
        if self.heads.len() <= key.index() {
            self.heads.resize(key.index() + 1, (0, 0, 0));
        }
        let h = &mut self.heads[key.index()];
        if h.2 == 0 {
            *h = (at, at, 1);
        } else {
            self.links[h.1 as usize].1 = at;
            h.1 = at;
            h.2 += 1;
        }
    }

    fn len(&self, key: &Id) -> usize {
        self.heads.get(key.index()).map_or(0, |h| h.2 as usize)
    }

    /// The entries of `key`, in push order.
    fn get(&self, key: &Id) -> impl Iterator<Item = usize> + '_ {
        let mut at = match self.heads.get(key.index()) {
            Some(h) if h.2 > 0 => h.0,
            _ => u32::MAX,
        };
        std::iter::from_fn(move || {
            let &(k, next) = self.links.get(at as usize)?;
            at = next;
            Some(k as usize)
        })
    }
}

/// A hash of a list as a multiset (order-free, additive: the signature of a concatenation is
/// the sum of the parts'). Equal lists have equal signatures; the converse is checked exactly.
fn signature(set: &[Id]) -> u64 {
    set.iter().fold(0u64, |acc, x| {
        // splitmix64 of the id.
        let mut z = u64::from(x.0).wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        acc.wrapping_add(z ^ (z >> 31))
    })
}

impl SetTable {
    /// An empty table for ids below `nodes`, with room for `entries` lists of `items` ids in all
    /// (grown one doubling at a time, the lists and indexes cost more reallocation than work).
    /// Empties the table, with room as for ids below `nodes` and `entries` lists of `items` ids
    /// in all (grown one doubling at a time, the lists and indexes cost more reallocation than
    /// work); the storage of an earlier schedule is kept.
    fn reset(&mut self, nodes: usize, entries: usize, items: usize) {
        emptied(&mut self.entries, entries);
        emptied(&mut self.items, items);
        self.index.clear();
        self.index.reserve(entries);
        emptied(&mut self.next_same, entries);
        emptied(&mut self.sigs, entries);
        self.postings.reset(nodes, items);
        self.by_max.reset(nodes, entries);
    }

    /// The list of entry `k`.
    fn list(&self, k: usize) -> &[Id] {
        let (a, b, _) = self.entries[k];
        &self.items[a as usize..b as usize]
    }

    fn push(&mut self, set: &[Id], o: Operand) {
        let k = self.entries.len();
        for &x in set {
            self.postings.push(x, k);
        }
        if let Some(&m) = set.iter().max() {
            self.by_max.push(m, k);
        }
        let sig = signature(set);
        self.sigs.push(sig);
        self.next_same.push(usize::MAX);
        // As a map from lists: the first entry of a list is the one found.
        // One lookup: an entry, not a `get` and then an `insert` (each hashing and probing).
        match self.index.entry(sig) {
            std::collections::hash_map::Entry::Vacant(v) => {
                v.insert(k);
            }
            std::collections::hash_map::Entry::Occupied(o) => {
                let mut j = *o.get();
                loop {
                    if self.list(j) == set {
                        break;
                    }
                    if self.next_same[j] == usize::MAX {
                        self.next_same[j] = k;
                        break;
                    }
                    j = self.next_same[j];
                }
            }
        }
        let start = self.items.len() as u32;
        self.items.extend_from_slice(set);
        self.entries.push((start, self.items.len() as u32, o));
    }

    /// Whether the sorted union of two keys is an entry.
    fn has_union(&self, a: &[Id], b: &[Id]) -> bool {
        self.contains(&Key::union(a, b))
    }

    /// The first pair (i < j, lexicographically) of operands with non-empty keys whose union
    /// is an entry. For each i, either the later operands are tried (signature first), or,
    /// when fewer, the entries holding i's first element name the only candidates j.
    /// `scratch` holds the signatures and their index between calls (cleared here).
    fn first_free_pair(&self, xs: &[(Operand, Key)], scratch: &mut PairScratch) -> Option<(usize, usize)> {
        if self.entries.is_empty() || xs.len() < 2 {
            return None;
        }
        let (sigs, at) = (&mut scratch.0, &mut scratch.1);
        sigs.clear();
        sigs.extend(xs.iter().map(|x| signature(&x.1)));
        // (signature, j) sorted: the operands of one signature are a run, in increasing j.
        at.clear();
        at.extend(xs.iter().enumerate().filter(|(_, x)| !x.1.is_empty()).map(|(j, _)| (sigs[j], j)));
        at.sort_unstable();
        let (sigs, at) = (&*sigs, &*at);
        let with_sig = |sig: u64| {
            let lo = at.partition_point(|&(s, _)| s < sig);
            let hi = lo + at[lo..].partition_point(|&(s, _)| s == sig);
            &at[lo..hi]
        };
        for i in 0..xs.len() {
            let ki = &xs[i].1;
            if ki.is_empty() {
                continue;
            }
            if self.postings.len(&ki[0]) < xs.len() - i - 1 {
                let mut best: Option<usize> = None;
                for k in self.postings.get(&ki[0]) {
                    if self.list(k).len() <= ki.len() {
                        continue;
                    }
                    for &(_, j) in with_sig(self.sigs[k].wrapping_sub(sigs[i])) {
                        if j <= i || best.is_some_and(|b| j >= b) {
                            continue;
                        }
                        if self.has_union(ki, &xs[j].1) {
                            best = Some(j);
                            break;
                        }
                    }
                }
                if let Some(j) = best {
                    return Some((i, j));
                }
            } else {
                for j in i + 1..xs.len() {
                    if xs[j].1.is_empty() || !self.index.contains_key(&sigs[i].wrapping_add(sigs[j])) {
                        continue;
                    }
                    if self.has_union(ki, &xs[j].1) {
                        return Some((i, j));
                    }
                }
            }
        }
        None
    }

    fn contains(&self, set: &[Id]) -> bool {
        self.first(set).is_some()
    }

    /// The first entry equal to `set`.
    fn first(&self, set: &[Id]) -> Option<usize> {
        let mut j = *self.index.get(&signature(set))?;
        while self.list(j) != set {
            j = self.next_same[j];
            if j == usize::MAX {
                return None;
            }
        }
        Some(j)
    }

    /// The operand of the first entry equal to `set`.
    fn find(&self, set: &[Id]) -> Option<Operand> {
        self.first(set).map(|k| self.entries[k].2)
    }

    /// The largest entry of ≥ 2 elements, fewer than `of`'s, all in `of` (distinct ids) and
    /// accepted by `keep`; of equal sizes the latest (as `Iterator::max_by_key`).
    fn largest_subset(&self, of: &[Id], keep: impl Fn(&[Id]) -> bool) -> Option<(Key, Operand)> {
        // Sums' terms and products' factors come sorted: membership by binary search.
        let members: Option<HashSet<Id>> = (!of.is_sorted()).then(|| of.iter().copied().collect());
        let member = |y: &Id| members.as_ref().map_or_else(|| of.binary_search(y).is_ok(), |m| m.contains(y));
        let mut best: Option<usize> = None;
        for x in of {
            for k in self.by_max.get(x) {
                let s = self.list(k);
                if s.len() < 2 || s.len() >= of.len() || !s.iter().all(member) || !keep(s) {
                    continue;
                }
                if best.is_none_or(|b| (s.len(), k) > (self.list(b).len(), b)) {
                    best = Some(k);
                }
            }
        }
        best.map(|k| (Key::copy_of(self.list(k)), self.entries[k].2))
    }
}

/// The signatures of [`SetTable::first_free_pair`]'s operands and (signature, position) of the
/// keyed ones, kept by the scheduler so that its every pairing step allocates neither.
type PairScratch = (Vec<u64>, Vec<(u64, usize)>);

/// A map from arena ids, stored densely by id: the scheduler's memos look up every node they
/// visit, and ids are small and dense. Never iterated, so it has no order to keep.
struct IdMap<V> {
    vals: Vec<Option<V>>,
}

impl<V: Copy> IdMap<V> {
    /// An empty map for ids below `n` in the storage `vals` (its contents dropped).
    fn in_storage(mut vals: Vec<Option<V>>, n: usize) -> Self {
        emptied(&mut vals, n);
        vals.resize(n, None);
        IdMap { vals }
    }

    fn get(&self, id: &Id) -> Option<&V> {
        self.vals.get(id.index())?.as_ref()
    }

    fn contains_key(&self, id: &Id) -> bool {
        self.get(id).is_some()
    }

    fn insert(&mut self, id: Id, v: V) {
        // The scheduler builds nodes as it goes (powers, reciprocals): the arena grows.
        if self.vals.len() <= id.index() {
            self.vals.resize(id.index() + 1, None);
        }
        self.vals[id.index()] = Some(v);
    }
}

/// Empties `v` with room for `n` elements: storage too small for them is replaced (grown as
/// `reserve` would, to at least twice its capacity), not reallocated, which would copy it.
fn emptied<T>(v: &mut Vec<T>, n: usize) {
    v.clear();
    if v.capacity() < n {
        *v = Vec::with_capacity(n.max(2 * v.capacity()));
    }
}

/// The scheduler's storage sized by the arena, left in [`Arena::scratch`] by one schedule for
/// the next (a model is scheduled several times): each is emptied before use, so that only its
/// capacity carries over, and large buffers are not allocated and freed again each time.
#[derive(Default)]
struct Buffers {
    memo: Vec<Option<Operand>>,
    den_uses: Vec<u32>,
    uses: Vec<u32>,
    invariant: Vec<Option<bool>>,
    live_factors: Vec<Id>,
    live_products: Vec<(usize, usize)>,
    live_postings: Lists,
    live_count: Vec<u32>,
    live_cands: Vec<usize>,
    products: SetTable,
    sums: SetTable,
    ready_at: Vec<u32>,
    lists: Vec<Vec<Id>>,
    operand_lists: Vec<Vec<(Operand, Key)>>,
    pair_scratch: PairScratch,
    /// `count_uses`' marks and stack.
    seen: Vec<bool>,
    stack: Vec<Id>,
}

struct Scheduler<'a> {
    ar: &'a mut Arena,
    options: Options,
    prog: Program,
    memo: IdMap<Operand>,
    /// Negated sums already emitted (−S as its own temp).
    neg_memo: IndexMap<Id, Operand>,
    next: u32,
    /// Computed products and sums, by their factor/term lists, for subset reuse.
    products: SetTable,
    sums: SetTable,
    /// How many live products divide by each base, by id.
    den_uses: Vec<u32>,
    /// How many live parents each node has, by id.
    uses: Vec<u32>,
    domain: Vec<Operand>,
    /// z → sqrt(z) for every live sqrt: negative powers of z and sqrt(z) then share one
    /// division 1/z (see `via_sqrt`).
    sqrt_of: IndexMap<Id, Id>,
    /// z → (E, q, 2z) with E = exp(−2|z|), q = 1/(1 + E): tanh and sech² of z share one exp.
    tanh_parts: IndexMap<Id, (Operand, Operand, Operand)>,
    /// The non-constant factor lists of every live product (for common sub-products), one
    /// after another: product k is `live_factors[live_products[k].0..live_products[k].1]`
    /// (no list allocated per product).
    live_factors: Vec<Id>,
    live_products: Vec<(usize, usize)>,
    /// Factor → the indices of the live products that hold it.
    live_postings: Lists,
    /// Scratch marks, one per live product (zero between uses).
    live_count: Vec<u32>,
    /// Scratch list of the candidate products of `common_subproduct` (empty between uses).
    live_cands: Vec<usize>,
    /// z → E·q² = sech²(z)/4.
    sech2_quarter: IndexMap<Id, Operand>,
    /// Symbols that change every sample (states, input, reference); the rest are parameters.
    varying: Vec<Id>,
    invariant_memo: IdMap<bool>,
    /// Estimated cycle at which each temp is ready (see `push`), by temp number.
    ready_at: Vec<u32>,
    /// Cleared lists reused by the recursive passes instead of allocated per node.
    lists: Vec<Vec<Id>>,
    /// Cleared operand lists of sums and products (their terms, the two groups of factors),
    /// reused as `lists` are.
    operand_lists: Vec<Vec<(Operand, Key)>>,
    pair_scratch: PairScratch,
    /// `count_uses`' marks and stack (kept for [`Buffers`]).
    seen: Vec<bool>,
    stack: Vec<Id>,
}

/// Schedules `outputs` (name, expression) into a straight-line program.
pub fn schedule(ar: &mut Arena, outputs: &[(String, Id)]) -> Program {
    schedule_with(ar, outputs, &[])
}

/// Scheduling choices that trade operations against dependency depth.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Options {
    /// The smallest set of factors shared by two products that is computed once, before
    /// either (0: never). Sharing saves multiplications but fixes the order in which the
    /// factors combine, which can lengthen the path or prevent other sharing.
    pub shared_factors: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options { shared_factors: 3 }
    }
}

/// As [`schedule`], told which symbols vary every sample (states, input, reference) so that
/// products pair their parameter-only factors first.
pub fn schedule_with(ar: &mut Arena, outputs: &[(String, Id)], varying: &[Id]) -> Program {
    schedule_opts(ar, outputs, varying, Options::default())
}

/// As [`schedule_with`], with explicit [`Options`].
pub fn schedule_opts(ar: &mut Arena, outputs: &[(String, Id)], varying: &[Id], options: Options) -> Program {
    schedule_owned(ar, outputs.to_vec(), varying, options)
}

/// As [`schedule_opts`], taking the outputs' names (moved into the program, not cloned).
pub(crate) fn schedule_owned(ar: &mut Arena, outputs: Vec<(String, Id)>, varying: &[Id], options: Options) -> Program {
    let nodes = ar.len();
    // Bounds for the lists `count_uses` fills (the live part of the arena is less): reserved
    // once rather than grown by doubling.
    let all_edges = ar.size() - nodes;
    let mut b: Buffers = ar.scratch.take().unwrap_or_default();
    let zeros = |mut v: Vec<u32>| {
        emptied(&mut v, nodes);
        v.resize(nodes, 0);
        v
    };
    let (den_uses, uses) = (zeros(b.den_uses), zeros(b.uses));
    emptied(&mut b.live_factors, all_edges);
    emptied(&mut b.live_products, nodes);
    b.live_postings.reset(nodes, all_edges);
    // Zero between uses already (see `common_subproduct`); emptied all the same.
    b.live_count.clear();
    b.live_cands.clear();
    b.ready_at.clear();
    let mut s = Scheduler {
        options,
        ar,
        prog: Program::default(),
        memo: IdMap::in_storage(b.memo, nodes),
        neg_memo: IndexMap::default(),
        next: 0,
        products: b.products,
        sums: b.sums,
        den_uses,
        uses,
        domain: Vec::new(),
        sqrt_of: IndexMap::default(),
        tanh_parts: IndexMap::default(),
        sech2_quarter: IndexMap::default(),
        live_factors: b.live_factors,
        live_products: b.live_products,
        live_postings: b.live_postings,
        live_count: b.live_count,
        live_cands: b.live_cands,
        varying: varying.to_vec(),
        invariant_memo: IdMap::in_storage(b.invariant, nodes),
        ready_at: b.ready_at,
        lists: b.lists,
        operand_lists: b.operand_lists,
        pair_scratch: b.pair_scratch,
        seen: b.seen,
        stack: b.stack,
    };
    let (live, edges) = s.count_uses(&outputs);
    // Sized once from the live part of the arena: about one instruction and one table entry per
    // live node or edge.
    s.products.reset(nodes, live, edges);
    s.sums.reset(nodes, live, edges);
    s.prog.instrs.reserve(edges);
    emptied(&mut s.ready_at, edges);
    for (name, id) in outputs {
        let o = s.emit(id);
        let o = match o {
            // Outputs that are plain symbols or constants still get a named binding.
            Operand::Temp(k) if !s.prog.names.contains_key(&k) => {
                s.prog.names.insert(k, name.clone());
                o
            }
            _ => o,
        };
        s.prog.outputs.push((name, o));
    }
    let mut dom = s.domain.clone().into_iter();
    if let Some(first) = dom.next() {
        let mut acc = first;
        for d in dom {
            acc = s.push(Op::And(acc, d));
        }
        s.prog.domain = Some(acc);
    }
    // The pooled lists come back cleared (`give_list`), the rest is emptied by the next user.
    let b = Buffers {
        memo: s.memo.vals,
        den_uses: s.den_uses,
        uses: s.uses,
        invariant: s.invariant_memo.vals,
        live_factors: s.live_factors,
        live_products: s.live_products,
        live_postings: s.live_postings,
        live_count: s.live_count,
        live_cands: s.live_cands,
        products: s.products,
        sums: s.sums,
        ready_at: s.ready_at,
        lists: s.lists,
        operand_lists: s.operand_lists,
        pair_scratch: s.pair_scratch,
        seen: s.seen,
        stack: s.stack,
    };
    s.ar.scratch.put(b);
    s.prog
}

impl Scheduler<'_> {
    /// Counts the live parents of each node (and the divisions by each base, the live products'
    /// factors, the live sqrt); returns the numbers of live nodes and of their children.
    fn count_uses(&mut self, outputs: &[(String, Id)]) -> (usize, usize) {
        // Marks by id and children read in place: one pass, no per-node lists.
        let mut seen = std::mem::take(&mut self.seen);
        emptied(&mut seen, self.ar.len());
        seen.resize(self.ar.len(), false);
        // At most every edge and output is pushed.
        let mut stack = std::mem::take(&mut self.stack);
        emptied(&mut stack, outputs.len() + self.ar.size() - self.ar.len());
        stack.extend(outputs.iter().map(|o| o.1));
        let (mut live, mut edges) = (0, 0);
        while let Some(id) = stack.pop() {
            if std::mem::replace(&mut seen[id.index()], true) {
                continue;
            }
            live += 1;
            if let Node::Call(Func::Sqrt, z) = self.ar.node(id) {
                self.sqrt_of.insert(z, id);
            }
            if let Node::Prod(fs) = self.ar.node(id) {
                let start = self.live_factors.len();
                for &f in fs.iter() {
                    if self.ar.as_const(f).is_none() {
                        self.live_factors.push(f);
                        self.live_postings.push(f, self.live_products.len());
                    }
                }
                self.live_products.push((start, self.live_factors.len()));
                for &f in fs.iter() {
                    if let Node::Pow(b, k) = self.ar.node(f) {
                        if k < 0 {
                            self.den_uses[b.index()] += 1;
                        }
                    }
                }
            }
            let kids = self.ar.operands(id);
            edges += kids.len();
            for &k in kids {
                self.uses[k.index()] += 1;
                stack.push(k);
            }
        }
        self.seen = seen;
        self.stack = stack;
        // Every live node is memoized once: no rehashing on the way.
        (live, edges)
    }

    fn take_list(&mut self) -> Vec<Id> {
        self.lists.pop().unwrap_or_default()
    }

    fn give_list(&mut self, mut v: Vec<Id>) {
        v.clear();
        self.lists.push(v);
    }

    fn take_operands(&mut self) -> Vec<(Operand, Key)> {
        self.operand_lists.pop().unwrap_or_default()
    }

    fn give_operands(&mut self, mut v: Vec<(Operand, Key)>) {
        v.clear();
        self.operand_lists.push(v);
    }

    /// The terms or factors of a sum or product in a pooled list.
    fn children_list(&mut self, id: Id) -> Vec<Id> {
        let mut v = self.take_list();
        if let Node::Sum(xs) | Node::Prod(xs) = self.ar.node(id) {
            v.extend_from_slice(xs);
        }
        v
    }

    fn push(&mut self, op: Op) -> Operand {
        let dst = self.next;
        self.next += 1;
        // Estimated completion time, used to combine the earliest-ready operands first so that
        // late ones join the tree near its root.
        let t = start_of(&op, &self.ready_at) + latency(&op);
        // `dst` is the next number: the list grows by one.
        self.ready_at.push(t);
        self.prog.instrs.push(Instr { dst, op });
        Operand::Temp(dst)
    }

    fn ready(&self, o: &Operand) -> u32 {
        match o {
            Operand::Temp(k) => self.ready_at.get(*k as usize).copied().unwrap_or(0),
            _ => 0,
        }
    }

    fn emit(&mut self, id: Id) -> Operand {
        if let Some(&o) = self.memo.get(&id) {
            return o;
        }
        // The children are read into a pooled list below.
        let node = self.ar.node(id).without_children();
        let o = match node {
            Node::Const(b) => Operand::Const(f64::from_bits(b)),
            Node::Sym(k) => Operand::Sym(k),
            // tanh(z) = sign(z)·(1 − E)/(1 + E) and sech²(z) = 4E/(1 + E)², E = exp(−2|z|):
            // one exp for both, sech² accurate to a few ulps where tanh has rounded to ±1.
            Node::Call(Func::Tanh, z) => {
                let (e, q, zo) = self.tanh_parts(z);
                let om = self.push(Op::Sub(Operand::Const(1.0), e));
                let m = self.push(Op::Mul(om, q));
                self.push(Op::CopySign(m, zo))
            }
            Node::Call(Func::Sech2, z) => {
                let eq2 = self.sech2_quarter(z);
                self.push(Op::Mul(Operand::Const(4.0), eq2))
            }
            Node::Call(f, z) => {
                let zo = self.emit(z);
                if matches!(f, Func::Sqrt | Func::Ln) {
                    let chk = self.push(Op::NonNeg(zo, f == Func::Ln));
                    self.domain.push(chk);
                }
                self.push(Op::Call(f, zo))
            }
            Node::Pow(b, k) => {
                if k > 0 {
                    self.power(b, k)
                } else if let Some(r) = self.via_sqrt(b, k) {
                    r
                } else {
                    let p = self.power(b, -k);
                    self.push(Op::Div(Operand::Const(1.0), p))
                }
            }
            Node::Sum(_) => {
                let ts = self.children_list(id);
                let o = self.sum(&ts, false);
                self.give_list(ts);
                o
            }
            Node::Prod(_) => {
                let fs = self.children_list(id);
                let o = self.product(id, &fs);
                self.give_list(fs);
                o
            }
        };
        self.memo.insert(id, o);
        o
    }

    /// b^k for k ≥ 1 by repeated multiplication, reusing b^(k−1)… when it exists.
    fn power(&mut self, b: Id, k: i32) -> Operand {
        let bo = self.emit(b);
        if k == 1 {
            return bo;
        }
        let p = self.ar.pow(b, k);
        if let Some(&o) = self.memo.get(&p) {
            return o;
        }
        let o = if k % 2 == 0 {
            let h = self.power(b, k / 2);
            self.push(Op::Mul(h, h))
        } else {
            let h = self.power(b, k - 1);
            self.push(Op::Mul(h, bo))
        };
        self.memo.insert(p, o);
        o
    }

    /// Σ terms (negated when `negate`): positive terms first so that signs become subtractions.
    fn sum(&mut self, ts: &[Id], negate: bool) -> Operand {
        // Reuse the largest computed sum contained in this one (only when not negating).
        let mut rest = self.take_list();
        rest.extend_from_slice(ts);
        let mut acc: Option<Operand> = None;
        if !negate {
            if let Some((sub, o)) = self.sums.largest_subset(ts, |_| true) {
                rest.retain(|x| !sub.contains(x));
                acc = Some(o);
            }
        }
        // Each term as (magnitude operand, the id of its positive version) in the group of its
        // effective sign; partial sums of positive terms are shared by their term sets.
        let mut pos = self.take_operands();
        let mut neg = self.take_operands();
        for &t in &rest {
            let (c, r) = self.ar.split_coef(t);
            let (sign, mag, key) = match r {
                None => (c < 0.0, Operand::Const(c.abs()), Key::empty()),
                Some(r) => {
                    let pos_id = if c.abs() == 1.0 {
                        r
                    } else {
                        let k = self.ar.num(c.abs());
                        self.ar.mul(&[k, r])
                    };
                    (c < 0.0, self.emit(pos_id), Key::one(pos_id))
                }
            };
            if sign != negate { neg.push((mag, key)) } else { pos.push((mag, key)) }
        }
        self.give_list(rest);
        // Balanced trees, not chains: the same op count, a shorter dependency path.
        if let Some(a) = acc {
            pos.insert(0, (a, Key::empty()));
        }
        let p = self.shared_tree(pos, false);
        let n = self.shared_tree(neg, false);
        let all_negative = p.is_none() && n.is_some();
        let acc = match (p, n) {
            (Some(p), Some(n)) => Some(self.push(Op::Sub(p, n))),
            (Some(p), None) => Some(p),
            (None, Some(n)) => Some(self.push(Op::Neg(n))),
            (None, None) => None,
        };
        let o = acc.unwrap_or(Operand::Const(0.0));
        // An all-negative sum is a negation: sums containing its terms use the positive partial
        // sum and subtract it, rather than add this negated copy.
        if !negate && !all_negative {
            self.sums.push(ts, o);
        }
        o
    }

    fn product(&mut self, id: Id, fs: &[Id]) -> Operand {
        let (c, factors): (f64, &[Id]) = match self.ar.as_const(fs[0]) {
            Some(c) => (c, &fs[1..]),
            None => (1.0, fs),
        };
        // A constant −1 times a sum used only here: emit the sum with flipped signs.
        if c == -1.0 && factors.len() == 1 && matches!(self.ar.node(factors[0]), Node::Sum(_)) {
            if let Some(&o) = self.neg_memo.get(&factors[0]) {
                return o;
            }
            if !self.memo.contains_key(&factors[0]) {
                let ts = self.children_list(factors[0]);
                let o = self.sum(&ts, true);
                self.give_list(ts);
                self.neg_memo.insert(factors[0], o);
                return o;
            }
        }
        // −(S·…) with a sum S not computed elsewhere: flip S's signs instead of negating.
        let mut c = c;
        let mut flipped: Option<(Id, Operand)> = None;
        if c == -1.0 && factors.len() > 1 {
            let cand = factors.iter().copied().find(|f| {
                matches!(self.ar.node(*f), Node::Sum(_))
                    && !self.memo.contains_key(f)
                    && self.uses.get(f.index()).copied().unwrap_or(0) <= 1
            });
            if let Some(f) = cand {
                let ts = self.children_list(f);
                let o = self.sum(&ts, true);
                self.give_list(ts);
                flipped = Some((f, o));
                c = 1.0;
            }
        }
        // The largest factor set this product shares with another live product is computed
        // first, as a product of its own, so that both use it.
        if let Some(common) = self.common_subproduct(factors) {
            let sub = self.ar.mul(&common);
            self.emit(sub);
        }
        // The non-constant core, reusing the largest computed product it contains.
        let mut rest = self.take_list();
        rest.extend_from_slice(factors);
        let mut acc: Option<Operand> = None;
        let mut used_sub = Key::empty();
        if let Some((sub, o)) = self.products.largest_subset(factors, |s| flipped.is_none_or(|(g, _)| !s.contains(&g)))
        {
            rest.retain(|x| !sub.contains(x));
            acc = Some(o);
            used_sub = sub;
        }
        let mut num = self.take_operands();
        let mut den: Vec<Operand> = Vec::new();
        let mut scale = 1.0;
        for &f in &rest {
            let (pow, sech2) = match self.ar.node(f) {
                Node::Pow(b, k) => (Some((b, k)), None),
                Node::Call(Func::Sech2, z) => (None, Some(z)),
                _ => (None, None),
            };
            match (pow, sech2) {
                (Some((b, k)), _) if k < 0 => {
                    if let Some(r) = self.via_sqrt(b, k) {
                        num.push((r, Key::one(f)));
                    } else if self.den_uses.get(b.index()).copied().unwrap_or(0) >= 2 {
                        // Shared reciprocal 1/b, then its power.
                        let inv = self.ar.pow(b, -1);
                        let r = self.emit(inv);
                        let o = if k == -1 { r } else { self.power_of_operand(inv, r, -k) };
                        num.push((o, Key::one(f)));
                    } else {
                        den.push(self.power(b, -k));
                    }
                }
                // sech² = 4·E·q²: the 4 joins the product's constant.
                (_, Some(z)) => {
                    let o = self.sech2_quarter(z);
                    let quarter = self.ar.num(0.25);
                    let key = self.ar.mul(&[quarter, f]);
                    scale *= 4.0;
                    num.push((o, Key::one(key)));
                }
                _ if flipped.is_some_and(|(g, _)| g == f) => {
                    if let Some((_, o)) = flipped {
                        num.push((o, Key::empty()));
                    }
                }
                _ => {
                    let o = self.emit(f);
                    num.push((o, Key::one(f)));
                }
            }
        }
        self.give_list(rest);
        let k = c.abs() * scale;
        if k != 1.0 {
            let kid = self.ar.num(k);
            num.insert(0, (Operand::Const(k), Key::one(kid)));
        }
        if let Some(a) = acc {
            num.insert(0, (a, used_sub));
        }
        let acc = self.shared_tree(num, true);
        let dacc = self.tree(den, Op::Mul);
        let mut o = match (acc, dacc) {
            (Some(a), Some(d)) => self.push(Op::Div(a, d)),
            (None, Some(d)) => self.push(Op::Div(Operand::Const(1.0), d)),
            (Some(a), None) => a,
            (None, None) => Operand::Const(1.0),
        };
        if c.abs() == 1.0 && factors.len() >= 2 && flipped.is_none() {
            self.products.push(factors, o);
        }
        if c < 0.0 {
            o = self.push(Op::Neg(o));
        }
        let _ = id;
        o
    }

    /// The largest set of at least `options.shared_factors` factors (sech² aside) that `factors`
    /// shares with another live product, when
    /// it is a proper subset of `factors` and not computed yet.
    fn common_subproduct(&mut self, factors: &[Id]) -> Option<Vec<Id>> {
        if self.options.shared_factors == 0 {
            return None;
        }
        // Only live products that share at least `shared_factors` (non-sech²) factors can
        // qualify, and each such product holds one of any |F| − shared_factors + 1 of the
        // factors F: the candidates are the products holding one of the rarest that many,
        // visited in the order of `live_products`.
        let thr = self.options.shared_factors;
        let mut own = self.take_list();
        own.extend(factors.iter().copied().filter(|&f| !matches!(self.ar.node(f), Node::Call(Func::Sech2, _))));
        if own.len() < thr {
            self.give_list(own);
            return None;
        }
        let postings = &self.live_postings;
        own.sort_by_key(|f| postings.len(f));
        let mut seen = std::mem::take(&mut self.live_count);
        seen.resize(self.live_products.len(), 0);
        let mut cands = std::mem::take(&mut self.live_cands);
        for f in &own[..own.len() - thr + 1] {
            for k in postings.get(f) {
                if seen[k] == 0 {
                    seen[k] = 1;
                    cands.push(k);
                }
            }
        }
        for &k in &cands {
            seen[k] = 0;
        }
        self.live_count = seen;
        cands.sort_unstable();
        let mut best: Option<Vec<Id>> = None;
        // `own` as a set: `factors` (sorted, as a product's are) by binary search, sech² aside.
        let members: Option<HashSet<Id>> = (!factors.is_sorted()).then(|| own.iter().copied().collect());
        let ar = &*self.ar;
        let member = |f: &&Id| match &members {
            Some(m) => m.contains(*f),
            None => factors.binary_search(f).is_ok() && !matches!(ar.node(**f), Node::Call(Func::Sech2, _)),
        };
        for other in cands.iter().map(|&k| &self.live_factors[self.live_products[k].0..self.live_products[k].1]) {
            if other == factors {
                continue;
            }
            // The size of the common set first (other's factors are distinct): most candidates
            // cannot beat the best so far.
            let size = other.iter().filter(member).count();
            if size < thr || size >= factors.len() || best.as_ref().is_some_and(|b| size <= b.len()) {
                continue;
            }
            // sech² stays out: its 4 belongs in the outer product's constant.
            let common: Vec<Id> = factors
                .iter()
                .copied()
                .filter(|f| other.contains(f) && !matches!(self.ar.node(*f), Node::Call(Func::Sech2, _)))
                .collect();
            if self.options.shared_factors > 0
                && common.len() >= self.options.shared_factors
                && common.len() < factors.len()
                && best.as_ref().is_none_or(|b| common.len() > b.len())
                && !self.products.contains(&common)
            {
                best = Some(common);
            }
        }
        cands.clear();
        self.live_cands = cands;
        self.give_list(own);
        best
    }

    /// Combines operands pairwise in a balanced tree (products when `is_product`, else sums of
    /// positive terms); each partial result of known operands is looked up (and registered) by
    /// its factor or term set, so `wa·ρ3` or `pb·x3 + pc·x2` is computed once however many
    /// expressions contain it. Constants are keyed by their node; operands with an empty set
    /// (reused sub-results, negated sums) are never shared.
    fn shared_tree(&mut self, xs: Vec<(Operand, Key)>, is_product: bool) -> Option<Operand> {
        if !is_product {
            return self.pair_reduce(xs, false).map(|x| x.0);
        }
        // Parameter-only factors (ρ2/ρ1, wa·ρ3/ρ2, 0.5·a, …) are multiplied together first, as
        // one shared sub-product: those are the ones that recur across products.
        let (mut inv, mut var) = (self.take_operands(), self.take_operands());
        let mut xs = xs;
        for x in xs.drain(..) {
            if !x.1.is_empty() && x.1.iter().all(|&f| self.invariant(f)) { inv.push(x) } else { var.push(x) }
        }
        self.give_operands(xs);
        if let Some(a) = self.pair_reduce(inv, true) {
            // The parameter-only sub-product is ready early: it joins the varying factors in
            // readiness order (with the earliest of them), not after all of them.
            var.insert(0, a);
        }
        self.pair_reduce(var, true).map(|x| x.0)
    }

    /// Reduces operands Huffman-style: repeatedly combines the two that are ready earliest (ties
    /// in input order), so operands that arrive late join near the root. Partial results are
    /// shared by their factor/term sets.
    fn pair_reduce(&mut self, mut xs: Vec<(Operand, Key)>, is_product: bool) -> Option<(Operand, Key)> {
        while xs.len() > 1 {
            // A pair whose combination is already computed costs nothing: take it first. Else
            // the two earliest-ready operands (stable: first occurrence wins ties).
            let table = if is_product { &self.products } else { &self.sums };
            let free = table.first_free_pair(&xs, &mut self.pair_scratch);
            let (i, j) = match free {
                Some(p) => p,
                None => {
                    // The two least (ready, position): as sorting by that key and taking the
                    // first two.
                    let (mut first, mut second) = ((u32::MAX, usize::MAX), (u32::MAX, usize::MAX));
                    for (i, x) in xs.iter().enumerate() {
                        let key = (self.ready(&x.0), i);
                        if key < first {
                            second = first;
                            first = key;
                        } else if key < second {
                            second = key;
                        }
                    }
                    (first.1.min(second.1), first.1.max(second.1))
                }
            };
            let b = xs.remove(j);
            let a = xs.remove(i);
            let shareable = !a.1.is_empty() && !b.1.is_empty();
            let set = Key::union(&a.1, &b.1);
            let table = if is_product { &self.products } else { &self.sums };
            let found = if shareable { table.find(&set) } else { None };
            let combined = match found {
                Some(o) => (o, set),
                None => {
                    let o = self.push(if is_product { Op::Mul(a.0, b.0) } else { Op::Add(a.0, b.0) });
                    if shareable {
                        if is_product {
                            self.products.push(&set, o);
                        } else {
                            self.sums.push(&set, o);
                        }
                        (o, set)
                    } else {
                        (o, Key::empty())
                    }
                }
            };
            xs.insert(i, combined);
        }
        let last = xs.pop();
        self.give_operands(xs);
        last
    }

    /// True when `id` depends on no state, input or reference symbol (cached).
    fn invariant(&mut self, id: Id) -> bool {
        if let Some(&v) = self.invariant_memo.get(&id) {
            return v;
        }
        // Bottom-up over the children (memoized), not one walk per varying symbol and node.
        let v = match self.ar.node(id) {
            Node::Const(_) => true,
            Node::Sym(_) => !self.varying.contains(&id),
            Node::Sum(_) | Node::Prod(_) => {
                let xs = self.children_list(id);
                let v = xs.iter().all(|&x| self.invariant(x));
                self.give_list(xs);
                v
            }
            Node::Pow(b, _) | Node::Call(_, b) => self.invariant(b),
        };
        self.invariant_memo.insert(id, v);
        v
    }

    /// Combines operands pairwise into a balanced tree of `op`.
    fn tree(&mut self, mut xs: Vec<Operand>, op: fn(Operand, Operand) -> Op) -> Option<Operand> {
        while xs.len() > 1 {
            let mut next = Vec::with_capacity(xs.len().div_ceil(2));
            for pair in xs.chunks(2) {
                next.push(if pair.len() == 2 { self.push(op(pair[0], pair[1])) } else { pair[0] });
            }
            xs = next;
        }
        xs.pop()
    }

    /// E = exp(−2|z|) and q = 1/(1 + E), computed once per argument z, with the operand of 2z
    /// (which has z's sign). −|2z| is one copysign; 2z folds into z's constant when it has one
    /// (z = a·x/2 gives 2z = a·x).
    fn tanh_parts(&mut self, z: Id) -> (Operand, Operand, Operand) {
        if let Some(&p) = self.tanh_parts.get(&z) {
            return p;
        }
        let two = self.ar.num(2.0);
        let z2 = self.ar.mul(&[two, z]);
        let zo = self.emit(z2);
        let m = self.push(Op::CopySign(zo, Operand::Const(-1.0)));
        let e = self.push(Op::Call(Func::Exp, m));
        let d = self.push(Op::Add(Operand::Const(1.0), e));
        let q = self.push(Op::Div(Operand::Const(1.0), d));
        self.tanh_parts.insert(z, (e, q, zo));
        (e, q, zo)
    }

    /// sech²(z)/4 = E·q²; products fold the 4 into their coefficient.
    fn sech2_quarter(&mut self, z: Id) -> Operand {
        if let Some(&o) = self.sech2_quarter.get(&z) {
            return o;
        }
        let (e, q, _) = self.tanh_parts(z);
        let q2 = self.push(Op::Mul(q, q));
        let o = self.push(Op::Mul(e, q2));
        self.sech2_quarter.insert(z, o);
        o
    }

    /// Negative powers around a live sqrt(z), from one division 1/z that runs beside the sqrt
    /// (not after it): z^−m = (1/z)^m and sqrt(z)^−(2m+1) = sqrt(z)·(1/z)^(m+1).
    fn via_sqrt(&mut self, b: Id, k: i32) -> Option<Operand> {
        if self.sqrt_of.contains_key(&b) {
            let iz = self.recip_of(b);
            let key = self.ar.pow(b, -1);
            return Some(self.power_of_operand(key, iz, -k));
        }
        let Node::Call(Func::Sqrt, z) = self.ar.node(b) else { return None };
        if k % 2 == 0 {
            return None;
        }
        let isq_key = self.ar.pow(b, -1);
        let isq = match self.memo.get(&isq_key) {
            Some(&o) => o,
            None => {
                let iz = self.recip_of(z);
                let g = self.emit(b);
                let o = self.push(Op::Mul(g, iz));
                self.memo.insert(isq_key, o);
                o
            }
        };
        let m = (-k - 1) / 2;
        if m == 0 {
            return Some(isq);
        }
        let iz = self.recip_of(z);
        let iz_key = self.ar.pow(z, -1);
        let izm = self.power_of_operand(iz_key, iz, m);
        Some(self.push(Op::Mul(isq, izm)))
    }

    /// 1/z by one division, memoized as z⁻¹.
    fn recip_of(&mut self, z: Id) -> Operand {
        let key = self.ar.pow(z, -1);
        if let Some(&o) = self.memo.get(&key) {
            return o;
        }
        let zo = self.emit(z);
        let o = self.push(Op::Div(Operand::Const(1.0), zo));
        self.memo.insert(key, o);
        o
    }

    /// (1/b)^k given the operand of 1/b.
    fn power_of_operand(&mut self, inv: Id, r: Operand, k: i32) -> Operand {
        let p = self.ar.pow(inv, k);
        if let Some(&o) = self.memo.get(&p) {
            return o;
        }
        let o = if k == 1 {
            r
        } else if k % 2 == 0 {
            let h = self.power_of_operand(inv, r, k / 2);
            self.push(Op::Mul(h, h))
        } else {
            let h = self.power_of_operand(inv, r, k - 1);
            self.push(Op::Mul(h, r))
        };
        self.memo.insert(p, o);
        o
    }
}
