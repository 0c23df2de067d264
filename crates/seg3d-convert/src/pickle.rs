//! A restricted reader of Python pickles: it understands the data a weights file holds (dicts,
//! lists, tuples, strings, bytes, numbers, booleans, `None`) and records calls of the globals
//! the caller allows (numpy's array reconstruction, torch's tensor rebuild, ...) as inert
//! [`Pickled::Call`] values for the format modules to interpret. It never executes anything:
//! a pickle that names any other global (`os.system`, `builtins.eval`, ...) is refused with an
//! error that names it, before anything else happens.
//!
//! The virtual machine keeps containers and call results on a heap and hands out references,
//! because pickles mutate objects after memoising them (`EMPTY_DICT`, `BINPUT`, `SETITEMS`; a
//! numpy dtype gets its `BUILD` state after it was memoised and is then fetched from the memo
//! by every later array). [`load`] turns the final heap graph into a plain tree.

use std::collections::HashMap;
use std::rc::Rc;

use thiserror::Error;

/// Why a pickle was refused.
#[derive(Debug, Error)]
pub enum PickleError {
    /// The pickle names a global outside the allowed list.
    #[error(
        "the pickle asks for the Python global `{global}`, which a weights file never needs; refusing it \
         (nothing was executed). Only a checkpoint's own data can be converted"
    )]
    ForbiddenGlobal {
        /// `module.name`.
        global: String,
    },
    /// The data ended before the pickle did.
    #[error("the pickle ends early at byte {at} (the file is truncated or not a pickle)")]
    Truncated {
        /// Offset of the opcode that needed more bytes.
        at: usize,
    },
    /// An opcode this reader does not implement.
    #[error("unsupported pickle opcode 0x{opcode:02x} ({name}) at byte {at}")]
    UnsupportedOpcode {
        /// The opcode byte.
        opcode: u8,
        /// Its name in Python's `pickletools`, or `unknown`.
        name: &'static str,
        /// Offset in the pickle.
        at: usize,
    },
    /// A structurally invalid pickle (stack underflow, bad memo index, ...).
    #[error("malformed pickle at byte {at}: {reason}")]
    Malformed {
        /// Offset of the opcode.
        at: usize,
        /// What was wrong.
        reason: String,
    },
    /// The object graph is deeper than [`MAX_DEPTH`] (or cyclic).
    #[error("the pickled object nests deeper than {MAX_DEPTH} levels (or refers to itself)")]
    TooDeep,
}

/// Result of the pickle reader.
pub type Result<T> = std::result::Result<T, PickleError>;

/// Deepest nesting [`load`] accepts; a state dict nests four or five levels.
pub const MAX_DEPTH: usize = 200;

/// A Python global, `module.name`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Global {
    /// Module path, e.g. `numpy.core.multiarray`.
    pub module: String,
    /// Attribute name, e.g. `_reconstruct`.
    pub name: String,
}

impl Global {
    /// `module.name`.
    pub fn full_name(&self) -> String {
        format!("{}.{}", self.module, self.name)
    }

    /// True when this is `module.name` for one of `names`.
    pub fn is_one_of(&self, names: &[&str]) -> bool {
        names.iter().any(|n| n.strip_prefix(self.module.as_str()).and_then(|r| r.strip_prefix('.')) == Some(&self.name))
    }
}

/// An unpickled value, as plain data.
#[derive(Debug, Clone, PartialEq)]
pub enum Pickled {
    /// `None`.
    None,
    /// `True` / `False`.
    Bool(bool),
    /// An integer (Python ints beyond 128 bits are refused).
    Int(i128),
    /// A float.
    Float(f64),
    /// A `str` (Python 2 `str` is decoded as latin-1, as `pickle.load(encoding="latin1")` does).
    Str(String),
    /// `bytes` or `bytearray`.
    Bytes(Vec<u8>),
    /// A list.
    List(Vec<Pickled>),
    /// A tuple.
    Tuple(Vec<Pickled>),
    /// A dict, in insertion order.
    Dict(Vec<(Pickled, Pickled)>),
    /// A reference to an allowed global that was not called.
    Global(Global),
    /// An allowed global called with `args` (`REDUCE`, `NEWOBJ`, `INST`, `OBJ`), with the
    /// state a later `BUILD` gave it.
    Call {
        /// The callable.
        func: Global,
        /// Positional arguments.
        args: Vec<Pickled>,
        /// `BUILD` state, if any.
        state: Option<Box<Pickled>>,
        /// Items `SETITEMS` added to the result (an `OrderedDict` built by a call).
        items: Vec<(Pickled, Pickled)>,
    },
    /// A persistent id (`BINPERSID`): how `torch.save` refers to its storages.
    PersistentId(Box<Pickled>),
}

impl Pickled {
    /// The string, if this is one.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            Pickled::Str(s) => Some(s),
            _ => None,
        }
    }

    /// The integer, if this is one (booleans count, as in Python).
    pub fn as_int(&self) -> Option<i128> {
        match self {
            Pickled::Int(i) => Some(*i),
            Pickled::Bool(b) => Some(*b as i128),
            _ => None,
        }
    }

    /// The elements of a tuple or list.
    pub fn as_seq(&self) -> Option<&[Pickled]> {
        match self {
            Pickled::Tuple(v) | Pickled::List(v) => Some(v),
            _ => None,
        }
    }

    /// The items of a dict, or of a dict-like call result (`collections.OrderedDict()`).
    pub fn as_dict(&self) -> Option<&[(Pickled, Pickled)]> {
        match self {
            Pickled::Dict(items) => Some(items),
            Pickled::Call { func, args, items, .. }
                if func.is_one_of(&["collections.OrderedDict"]) && args.is_empty() =>
            {
                Some(items)
            }
            _ => None,
        }
    }

    /// A short description of the value's kind, for error messages.
    pub fn kind(&self) -> String {
        match self {
            Pickled::None => "None".into(),
            Pickled::Bool(_) => "bool".into(),
            Pickled::Int(_) => "int".into(),
            Pickled::Float(_) => "float".into(),
            Pickled::Str(_) => "str".into(),
            Pickled::Bytes(_) => "bytes".into(),
            Pickled::List(_) => "list".into(),
            Pickled::Tuple(_) => "tuple".into(),
            Pickled::Dict(_) => "dict".into(),
            Pickled::Global(g) => format!("global {}", g.full_name()),
            Pickled::Call { func, .. } => format!("{}(...)", func.full_name()),
            Pickled::PersistentId(_) => "persistent id".into(),
        }
    }
}

/// What a pickle may contain beyond plain data.
#[derive(Debug, Clone, Copy)]
pub struct Policy<'a> {
    /// The globals (`module.name`) it may name.
    pub globals: &'a [&'a str],
    /// Whether persistent ids (`torch.save`'s storage references) are allowed.
    pub persistent_ids: bool,
}

/// Reads one pickle from the start of `data`; returns the value and the number of bytes it
/// took (up to and including `STOP`), so that consecutive pickles can be read.
pub fn load(data: &[u8], policy: Policy<'_>) -> Result<(Pickled, usize)> {
    let mut vm =
        Machine { data, pos: 0, policy, stack: Vec::new(), marks: Vec::new(), memo: HashMap::new(), heap: Vec::new() };
    let root = vm.run()?;
    let consumed = vm.pos;
    let mut edges = vec![0usize; vm.heap.len()];
    count_edge(&root, &mut edges);
    for obj in &vm.heap {
        obj.for_each_value(|v| count_edge(v, &mut edges));
    }
    let mut r = Resolver { heap: vm.heap.into_iter().map(Some).collect(), edges, cache: HashMap::new() };
    let tree = r.resolve(&root, 0)?;
    Ok((tree, consumed))
}

/// A value on the machine's stack: scalars inline, everything mutable or large on the heap.
#[derive(Debug, Clone)]
enum Value {
    None,
    Bool(bool),
    Int(i128),
    Float(f64),
    /// Shared: memoising copies the stack top, and a protocol 2 array's data is a str.
    Str(Rc<str>),
    Ref(usize),
}

#[derive(Debug, Clone)]
enum Obj {
    Bytes(Vec<u8>),
    List(Vec<Value>),
    Tuple(Vec<Value>),
    Dict(Vec<(Value, Value)>),
    Global(Global),
    Call { func: Global, args: Vec<Value>, state: Option<Value>, items: Vec<(Value, Value)> },
    PersistentId(Value),
}

impl Obj {
    fn for_each_value(&self, mut f: impl FnMut(&Value)) {
        match self {
            Obj::Bytes(_) | Obj::Global(_) => {}
            Obj::List(v) | Obj::Tuple(v) => v.iter().for_each(f),
            Obj::Dict(items) => items.iter().for_each(|(k, v)| {
                f(k);
                f(v)
            }),
            Obj::Call { args, state, items, .. } => {
                args.iter().for_each(&mut f);
                if let Some(s) = state {
                    f(s);
                }
                items.iter().for_each(|(k, v)| {
                    f(k);
                    f(v)
                });
            }
            Obj::PersistentId(v) => f(v),
        }
    }
}

fn count_edge(v: &Value, edges: &mut [usize]) {
    if let Value::Ref(i) = v {
        edges[*i] += 1;
    }
}

/// Turns the heap graph into a tree. An object referred to more than once is resolved once
/// and its tree cloned for the other uses; bytes referred to once are moved, not copied (an
/// array's data is referred to once, and copying it would double the memory of a large
/// checkpoint). An object met again while it is being resolved is a cycle.
struct Resolver {
    heap: Vec<Option<Obj>>,
    edges: Vec<usize>,
    cache: HashMap<usize, Pickled>,
}

impl Resolver {
    fn resolve(&mut self, v: &Value, depth: usize) -> Result<Pickled> {
        if depth > MAX_DEPTH {
            return Err(PickleError::TooDeep);
        }
        let idx = match v {
            Value::None => return Ok(Pickled::None),
            Value::Bool(b) => return Ok(Pickled::Bool(*b)),
            Value::Int(i) => return Ok(Pickled::Int(*i)),
            Value::Float(f) => return Ok(Pickled::Float(*f)),
            Value::Str(s) => return Ok(Pickled::Str(s.to_string())),
            Value::Ref(i) => *i,
        };
        if let Some(done) = self.cache.get(&idx) {
            return Ok(done.clone());
        }
        // Taken out while its children are resolved: meeting it again means a cycle.
        let obj = self.heap[idx].take().ok_or(PickleError::TooDeep)?;
        let out = match obj {
            Obj::Bytes(b) => Pickled::Bytes(b),
            Obj::List(v) => Pickled::List(self.seq(&v, depth)?),
            Obj::Tuple(v) => Pickled::Tuple(self.seq(&v, depth)?),
            Obj::Dict(items) => Pickled::Dict(self.items(&items, depth)?),
            Obj::Global(g) => Pickled::Global(g),
            Obj::Call { func, args, state, items } => Pickled::Call {
                func,
                args: self.seq(&args, depth)?,
                state: match state {
                    Some(s) => Some(Box::new(self.resolve(&s, depth + 1)?)),
                    None => None,
                },
                items: self.items(&items, depth)?,
            },
            Obj::PersistentId(p) => Pickled::PersistentId(Box::new(self.resolve(&p, depth + 1)?)),
        };
        if self.edges[idx] > 1 {
            self.cache.insert(idx, out.clone());
        }
        Ok(out)
    }

    fn seq(&mut self, vals: &[Value], depth: usize) -> Result<Vec<Pickled>> {
        vals.iter().map(|x| self.resolve(x, depth + 1)).collect()
    }

    fn items(&mut self, items: &[(Value, Value)], depth: usize) -> Result<Vec<(Pickled, Pickled)>> {
        items.iter().map(|(k, v)| Ok((self.resolve(k, depth + 1)?, self.resolve(v, depth + 1)?))).collect()
    }
}

struct Machine<'a> {
    data: &'a [u8],
    pos: usize,
    policy: Policy<'a>,
    stack: Vec<Value>,
    marks: Vec<usize>,
    memo: HashMap<u64, Value>,
    heap: Vec<Obj>,
}

fn opcode_name(op: u8) -> &'static str {
    match op {
        b'S' => "STRING",
        b'i' => "INST",
        b'o' => "OBJ",
        0x82 => "EXT1",
        0x83 => "EXT2",
        0x84 => "EXT4",
        0x8f => "EMPTY_SET",
        0x90 => "ADDITEMS",
        0x91 => "FROZENSET",
        0x92 => "NEWOBJ_EX",
        0x97 => "NEXT_BUFFER",
        0x98 => "READONLY_BUFFER",
        b'P' => "PERSID",
        _ => "unknown",
    }
}

impl<'a> Machine<'a> {
    fn malformed<T>(&self, at: usize, reason: impl Into<String>) -> Result<T> {
        Err(PickleError::Malformed { at, reason: reason.into() })
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        let at = self.pos;
        let end = at.checked_add(n).filter(|&e| e <= self.data.len()).ok_or(PickleError::Truncated { at })?;
        self.pos = end;
        Ok(&self.data[at..end])
    }

    fn u8(&mut self) -> Result<u8> {
        Ok(self.take(1)?[0])
    }

    fn u16(&mut self) -> Result<u16> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    fn u32(&mut self) -> Result<u32> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn u64(&mut self) -> Result<u64> {
        let b = self.take(8)?;
        Ok(u64::from_le_bytes(b.try_into().expect("8 bytes")))
    }

    /// A newline-terminated text argument (protocol 0 opcodes and `GLOBAL`).
    fn line(&mut self) -> Result<&'a str> {
        let at = self.pos;
        let bytes = self.take_line_bytes()?;
        std::str::from_utf8(bytes).or_else(|_| self.malformed(at, "a text argument is not UTF-8"))
    }

    fn take_line_bytes(&mut self) -> Result<&'a [u8]> {
        let at = self.pos;
        let rest = &self.data[at..];
        let n = rest.iter().position(|&b| b == b'\n').ok_or(PickleError::Truncated { at })?;
        self.pos += n + 1;
        Ok(&rest[..n])
    }

    fn length(&mut self, n: u64, at: usize) -> Result<usize> {
        let n = usize::try_from(n).map_err(|_| PickleError::Truncated { at })?;
        if n > self.data.len() - self.pos {
            return Err(PickleError::Truncated { at });
        }
        Ok(n)
    }

    fn utf8(&mut self, n: usize, at: usize) -> Result<Rc<str>> {
        let b = self.take(n)?;
        match std::str::from_utf8(b) {
            Ok(s) => Ok(Rc::from(s)),
            Err(_) => self.malformed(at, "a str is not valid UTF-8"),
        }
    }

    fn alloc(&mut self, obj: Obj) -> Value {
        self.heap.push(obj);
        Value::Ref(self.heap.len() - 1)
    }

    fn push(&mut self, v: Value) {
        self.stack.push(v);
    }

    fn pop(&mut self, at: usize) -> Result<Value> {
        let floor = self.marks.last().copied().unwrap_or(0);
        if self.stack.len() <= floor {
            return self.malformed(at, "stack underflow");
        }
        Ok(self.stack.pop().expect("checked above"))
    }

    fn pop_mark(&mut self, at: usize) -> Result<Vec<Value>> {
        let Some(mark) = self.marks.pop() else { return self.malformed(at, "no MARK on the stack") };
        Ok(self.stack.split_off(mark))
    }

    fn top_ref(&self, at: usize) -> Result<usize> {
        let floor = self.marks.last().copied().unwrap_or(0);
        match self.stack.last() {
            Some(Value::Ref(i)) if self.stack.len() > floor => Ok(*i),
            _ => self.malformed(at, "the operation needs a container on the stack"),
        }
    }

    fn global(&mut self, module: &str, name: &str) -> Result<Value> {
        let g = Global { module: module.to_string(), name: name.to_string() };
        if !g.is_one_of(self.policy.globals) {
            return Err(PickleError::ForbiddenGlobal { global: g.full_name() });
        }
        Ok(self.alloc(Obj::Global(g)))
    }

    fn callable(&self, v: &Value, at: usize) -> Result<Global> {
        match v {
            Value::Ref(i) => match &self.heap[*i] {
                Obj::Global(g) => Ok(g.clone()),
                _ => self.malformed(at, "only a global can be called"),
            },
            _ => self.malformed(at, "only a global can be called"),
        }
    }

    fn tuple_items(&self, v: &Value, at: usize) -> Result<Vec<Value>> {
        match v {
            Value::Ref(i) => match &self.heap[*i] {
                Obj::Tuple(items) => Ok(items.clone()),
                _ => self.malformed(at, "call arguments must be a tuple"),
            },
            _ => self.malformed(at, "call arguments must be a tuple"),
        }
    }

    fn call(&mut self, func: Global, args: Vec<Value>) -> Value {
        self.alloc(Obj::Call { func, args, state: None, items: Vec::new() })
    }

    fn memo_get(&self, key: u64, at: usize) -> Result<Value> {
        match self.memo.get(&key) {
            Some(v) => Ok(v.clone()),
            None => self.malformed(at, format!("memo entry {key} is not set")),
        }
    }

    fn memo_put(&mut self, key: u64, at: usize) -> Result<()> {
        let Some(v) = self.stack.last().cloned() else { return self.malformed(at, "memoising an empty stack") };
        self.memo.insert(key, v);
        Ok(())
    }

    fn set_items(&mut self, target: usize, pairs: Vec<Value>, at: usize) -> Result<()> {
        if !pairs.len().is_multiple_of(2) {
            return self.malformed(at, "SETITEMS with an odd number of values");
        }
        let mut it = pairs.into_iter();
        let mut new = Vec::new();
        while let (Some(k), Some(v)) = (it.next(), it.next()) {
            new.push((k, v));
        }
        match &mut self.heap[target] {
            Obj::Dict(items) | Obj::Call { items, .. } => {
                for (k, v) in new {
                    // A repeated key replaces the earlier value, as in a Python dict.
                    match items.iter_mut().find(|(old, _)| same_key(old, &k)) {
                        Some(slot) => slot.1 = v,
                        None => items.push((k, v)),
                    }
                }
                Ok(())
            }
            _ => self.malformed(at, "SETITEM on something that is not a dict"),
        }
    }

    fn append(&mut self, target: usize, values: Vec<Value>, at: usize) -> Result<()> {
        match &mut self.heap[target] {
            Obj::List(items) => {
                items.extend(values);
                Ok(())
            }
            _ => self.malformed(at, "APPEND on something that is not a list"),
        }
    }

    // Long on purpose (issue 27): the VM's opcode dispatch, one `match` arm per
    // opcode as in CPython's `pickle.py`; split up, the opcode table would be
    // scattered over functions that each hold a few unrelated arms.
    fn run(&mut self) -> Result<Value> {
        loop {
            let at = self.pos;
            let op = self.u8()?;
            match op {
                0x80 => {
                    let proto = self.u8()?;
                    if proto > 5 {
                        return self.malformed(at, format!("pickle protocol {proto} is newer than 5"));
                    }
                }
                0x95 => {
                    self.u64()?; // FRAME: a length hint only.
                }
                b'.' => {
                    let v = self.pop(at)?;
                    if !self.marks.is_empty() {
                        return self.malformed(at, "STOP inside a MARK");
                    }
                    return Ok(v);
                }
                b'(' => self.marks.push(self.stack.len()),
                b'0' => {
                    self.pop(at)?;
                }
                b'1' => {
                    self.pop_mark(at)?;
                }
                b'2' => {
                    let v = self.pop(at)?;
                    self.push(v.clone());
                    self.push(v);
                }
                b'N' => self.push(Value::None),
                0x88 => self.push(Value::Bool(true)),
                0x89 => self.push(Value::Bool(false)),
                b'J' => {
                    let v = self.u32()? as i32;
                    self.push(Value::Int(v as i128));
                }
                b'K' => {
                    let v = self.u8()?;
                    self.push(Value::Int(v as i128));
                }
                b'M' => {
                    let v = self.u16()?;
                    self.push(Value::Int(v as i128));
                }
                0x8a | 0x8b => {
                    let n = if op == 0x8a { self.u8()? as u64 } else { self.u32()? as u64 };
                    let n = self.length(n, at)?;
                    let bytes = self.take(n)?;
                    let v = long_from_le(bytes).ok_or(PickleError::Malformed {
                        at,
                        reason: format!("an integer of {n} bytes is too large"),
                    })?;
                    self.push(Value::Int(v));
                }
                b'I' | b'L' => {
                    let line = self.line()?;
                    let t = line.trim_end_matches('L');
                    let v = match t {
                        "01" if op == b'I' => Value::Bool(true),
                        "00" if op == b'I' => Value::Bool(false),
                        _ => match t.parse::<i128>() {
                            Ok(i) => Value::Int(i),
                            Err(_) => return self.malformed(at, format!("bad integer literal {line:?}")),
                        },
                    };
                    self.push(v);
                }
                b'G' => {
                    let b = self.take(8)?;
                    self.push(Value::Float(f64::from_be_bytes(b.try_into().expect("8 bytes"))));
                }
                b'F' => {
                    let line = self.line()?;
                    match line.parse::<f64>() {
                        Ok(f) => self.push(Value::Float(f)),
                        Err(_) => return self.malformed(at, format!("bad float literal {line:?}")),
                    }
                }
                b'X' | 0x8c | 0x8d => {
                    let n = match op {
                        b'X' => self.u32()? as u64,
                        0x8c => self.u8()? as u64,
                        _ => self.u64()?,
                    };
                    let n = self.length(n, at)?;
                    let s = self.utf8(n, at)?;
                    self.push(Value::Str(s));
                }
                b'V' => {
                    // Protocol 0 str: raw-unicode-escape (the pickler escapes `\\` itself, so
                    // every backslash starts a \uXXXX or \UXXXXXXXX escape).
                    let line = self.take_line_bytes()?;
                    let s = decode_raw_unicode_escape(line)
                        .ok_or(PickleError::Malformed { at, reason: "bad raw-unicode-escape string".into() })?;
                    self.push(Value::Str(s.into()));
                }
                b'T' | b'U' => {
                    // Python 2 str: decoded as latin-1 (pickle.load(..., encoding="latin1")).
                    let n = if op == b'T' { self.u32()? as u64 } else { self.u8()? as u64 };
                    let n = self.length(n, at)?;
                    let s: String = self.take(n)?.iter().map(|&b| b as char).collect();
                    self.push(Value::Str(s.into()));
                }
                b'B' | b'C' | 0x8e | 0x96 => {
                    let n = match op {
                        b'B' => self.u32()? as u64,
                        b'C' => self.u8()? as u64,
                        _ => self.u64()?,
                    };
                    let n = self.length(n, at)?;
                    let b = self.take(n)?.to_vec();
                    let v = self.alloc(Obj::Bytes(b));
                    self.push(v);
                }
                b']' => {
                    let v = self.alloc(Obj::List(Vec::new()));
                    self.push(v);
                }
                b'l' => {
                    let items = self.pop_mark(at)?;
                    let v = self.alloc(Obj::List(items));
                    self.push(v);
                }
                b'a' => {
                    let v = self.pop(at)?;
                    let t = self.top_ref(at)?;
                    self.append(t, vec![v], at)?;
                }
                b'e' => {
                    let items = self.pop_mark(at)?;
                    let t = self.top_ref(at)?;
                    self.append(t, items, at)?;
                }
                b')' => {
                    let v = self.alloc(Obj::Tuple(Vec::new()));
                    self.push(v);
                }
                b't' => {
                    let items = self.pop_mark(at)?;
                    let v = self.alloc(Obj::Tuple(items));
                    self.push(v);
                }
                0x85..=0x87 => {
                    let n = (op - 0x84) as usize;
                    let mut items = Vec::with_capacity(n);
                    for _ in 0..n {
                        items.push(self.pop(at)?);
                    }
                    items.reverse();
                    let v = self.alloc(Obj::Tuple(items));
                    self.push(v);
                }
                b'}' => {
                    let v = self.alloc(Obj::Dict(Vec::new()));
                    self.push(v);
                }
                b'd' => {
                    let items = self.pop_mark(at)?;
                    let v = self.alloc(Obj::Dict(Vec::new()));
                    let Value::Ref(i) = v else { unreachable!("alloc returns a reference") };
                    self.set_items(i, items, at)?;
                    self.push(v);
                }
                b's' => {
                    let v = self.pop(at)?;
                    let k = self.pop(at)?;
                    let t = self.top_ref(at)?;
                    self.set_items(t, vec![k, v], at)?;
                }
                b'u' => {
                    let items = self.pop_mark(at)?;
                    let t = self.top_ref(at)?;
                    self.set_items(t, items, at)?;
                }
                b'q' => {
                    let k = self.u8()? as u64;
                    self.memo_put(k, at)?;
                }
                b'r' => {
                    let k = self.u32()? as u64;
                    self.memo_put(k, at)?;
                }
                b'p' => {
                    let line = self.line()?;
                    let Ok(k) = line.parse::<u64>() else { return self.malformed(at, "bad PUT index") };
                    self.memo_put(k, at)?;
                }
                0x94 => {
                    let k = self.memo.len() as u64;
                    self.memo_put(k, at)?;
                }
                b'h' => {
                    let k = self.u8()? as u64;
                    let v = self.memo_get(k, at)?;
                    self.push(v);
                }
                b'j' => {
                    let k = self.u32()? as u64;
                    let v = self.memo_get(k, at)?;
                    self.push(v);
                }
                b'g' => {
                    let line = self.line()?;
                    let Ok(k) = line.parse::<u64>() else { return self.malformed(at, "bad GET index") };
                    let v = self.memo_get(k, at)?;
                    self.push(v);
                }
                b'c' => {
                    let module = self.line()?;
                    let name = self.line()?;
                    let v = self.global(module, name)?;
                    self.push(v);
                }
                0x93 => {
                    let name = self.pop(at)?;
                    let module = self.pop(at)?;
                    let (Value::Str(module), Value::Str(name)) = (module, name) else {
                        return self.malformed(at, "STACK_GLOBAL needs two strings");
                    };
                    let v = self.global(&module, &name)?;
                    self.push(v);
                }
                b'i' => {
                    let module = self.line()?;
                    let name = self.line()?;
                    let v = self.global(module, name)?;
                    let func = self.callable(&v, at)?;
                    let args = self.pop_mark(at)?;
                    let v = self.call(func, args);
                    self.push(v);
                }
                b'o' => {
                    let mut items = self.pop_mark(at)?;
                    if items.is_empty() {
                        return self.malformed(at, "OBJ without a class");
                    }
                    let cls = items.remove(0);
                    let func = self.callable(&cls, at)?;
                    let v = self.call(func, items);
                    self.push(v);
                }
                b'R' | 0x81 => {
                    let args = self.pop(at)?;
                    let func = self.pop(at)?;
                    let func = self.callable(&func, at)?;
                    let args = self.tuple_items(&args, at)?;
                    let v = self.call(func, args);
                    self.push(v);
                }
                b'b' => {
                    let state = self.pop(at)?;
                    let t = self.top_ref(at)?;
                    match &mut self.heap[t] {
                        Obj::Call { state: slot, .. } => *slot = Some(state),
                        _ => return self.malformed(at, "BUILD on something that was not constructed by a call"),
                    }
                }
                b'Q' => {
                    if !self.policy.persistent_ids {
                        return self.malformed(at, "a persistent id (external reference) in a plain pickle");
                    }
                    let pid = self.pop(at)?;
                    let v = self.alloc(Obj::PersistentId(pid));
                    self.push(v);
                }
                other => {
                    return Err(PickleError::UnsupportedOpcode { opcode: other, name: opcode_name(other), at });
                }
            }
        }
    }
}

/// Keys compare equal when both are the same scalar (dict keys in weights files are strings
/// or small integers).
fn same_key(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Str(x), Value::Str(y)) => x == y,
        (Value::Int(x), Value::Int(y)) => x == y,
        (Value::Bool(x), Value::Bool(y)) => x == y,
        (Value::None, Value::None) => true,
        _ => false,
    }
}

/// Python's `raw-unicode-escape` codec as the pickler writes it.
fn decode_raw_unicode_escape(b: &[u8]) -> Option<String> {
    let mut out = String::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let digits = match (b[i], b.get(i + 1)) {
            (b'\\', Some(b'u')) => 4,
            (b'\\', Some(b'U')) => 8,
            (c, _) => {
                out.push(c as char);
                i += 1;
                continue;
            }
        };
        let hex = std::str::from_utf8(b.get(i + 2..i + 2 + digits)?).ok()?;
        out.push(char::from_u32(u32::from_str_radix(hex, 16).ok()?)?);
        i += 2 + digits;
    }
    Some(out)
}

/// A two's-complement little-endian integer of at most 16 bytes.
fn long_from_le(bytes: &[u8]) -> Option<i128> {
    if bytes.is_empty() {
        return Some(0);
    }
    if bytes.len() > 16 {
        return None;
    }
    let fill = if bytes[bytes.len() - 1] & 0x80 != 0 { 0xff } else { 0 };
    let mut buf = [fill; 16];
    buf[..bytes.len()].copy_from_slice(bytes);
    Some(i128::from_le_bytes(buf))
}

#[cfg(test)]
mod tests {
    use super::*;

    const NONE: Policy<'static> = Policy { globals: &[], persistent_ids: false };

    fn fixture(name: &str) -> Vec<u8> {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/convert").join(name);
        std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    fn s(v: &str) -> Pickled {
        Pickled::Str(v.into())
    }

    #[test]
    fn plain_data_of_protocol_2() {
        // pickle.dumps({'a': [1, -2, 3.5, None, True], 'b': (b'xy', 'z')}, protocol=2): bytes
        // objects in protocol 2 go through _codecs.encode, so this policy must allow it.
        let data = b"\x80\x02}q\x00(X\x01\x00\x00\x00aq\x01]q\x02(K\x01J\xfe\xff\xff\xffG@\x0c\x00\x00\x00\x00\x00\x00N\x88eX\x01\x00\x00\x00bq\x03c_codecs\nencode\nq\x04X\x02\x00\x00\x00xyq\x05X\x06\x00\x00\x00latin1q\x06\x86q\x07Rq\x08X\x01\x00\x00\x00zq\t\x86q\nu.";
        let policy = Policy { globals: &["_codecs.encode"], persistent_ids: false };
        let (v, n) = load(data, policy).unwrap();
        assert_eq!(n, data.len());
        let items = v.as_dict().unwrap();
        assert_eq!(items[0].0, s("a"));
        assert_eq!(
            items[0].1,
            Pickled::List(vec![
                Pickled::Int(1),
                Pickled::Int(-2),
                Pickled::Float(3.5),
                Pickled::None,
                Pickled::Bool(true)
            ])
        );
        let Pickled::Tuple(t) = &items[1].1 else { panic!("{:?}", items[1].1) };
        assert!(
            matches!(&t[0], Pickled::Call { func, args, .. } if func.full_name() == "_codecs.encode" && args == &[s("xy"), s("latin1")])
        );
        assert_eq!(t[1], s("z"));
    }

    #[test]
    fn os_system_is_refused_by_name() {
        // pickle.dumps of an object whose __reduce__ returns (os.system, ('echo pwned',)).
        let data = b"\x80\x04\x95\x25\x00\x00\x00\x00\x00\x00\x00\x8c\x05posix\x94\x8c\x06system\x94\x93\x94\x8c\necho pwned\x94\x85\x94R\x94.";
        let err = load(data, NONE).unwrap_err();
        assert!(matches!(&err, PickleError::ForbiddenGlobal { global } if global == "posix.system"), "{err}");
        assert!(err.to_string().contains("`posix.system`"));
        let data = b"cos\nsystem\n(S'echo pwned'\ntR.";
        let err = load(data, NONE).unwrap_err();
        assert!(matches!(&err, PickleError::ForbiddenGlobal { global } if global == "os.system"), "{err}");
    }

    #[test]
    fn inst_opcode_is_checked_like_global() {
        let err = load(b"(ibuiltins\neval\n.", NONE).unwrap_err();
        assert!(matches!(&err, PickleError::ForbiddenGlobal { global } if global == "builtins.eval"), "{err}");
    }

    #[test]
    fn an_allowed_global_is_not_an_allowed_prefix() {
        let policy = Policy { globals: &["numpy.dtype"], persistent_ids: false };
        let err = load(b"cnumpy\ndtypes\n.", policy).unwrap_err();
        assert!(matches!(&err, PickleError::ForbiddenGlobal { global } if global == "numpy.dtypes"), "{err}");
        let err = load(b"cnumpy.dtype\nx\n.", policy).unwrap_err();
        assert!(matches!(&err, PickleError::ForbiddenGlobal { .. }), "{err}");
    }

    #[test]
    fn truncation_is_reported_not_panicked() {
        let data = b"\x80\x02}q\x00(X\x05\x00\x00\x00modelq\x01K\x07u.";
        for cut in 0..data.len() {
            let err = load(&data[..cut], NONE).unwrap_err();
            assert!(
                matches!(err, PickleError::Truncated { .. } | PickleError::Malformed { .. }),
                "cut at {cut}: {err}"
            );
        }
        let (v, _) = load(data, NONE).unwrap();
        assert_eq!(v, Pickled::Dict(vec![(s("model"), Pickled::Int(7))]));
    }

    #[test]
    fn huge_lengths_do_not_allocate() {
        // BINBYTES8 claiming 2^62 bytes.
        let err = load(b"\x80\x04\x8e\x00\x00\x00\x00\x00\x00\x00\x40.", NONE).unwrap_err();
        assert!(matches!(err, PickleError::Truncated { .. }), "{err}");
    }

    #[test]
    fn memoised_objects_see_later_mutations() {
        // l = []; pickle.dumps((l, l)) after appending: EMPTY_LIST BINPUT 0, APPEND, BINGET 0.
        let data = b"\x80\x02]q\x00K\x01ah\x00\x86q\x01.";
        let (v, _) = load(data, NONE).unwrap();
        let one = Pickled::List(vec![Pickled::Int(1)]);
        assert_eq!(v, Pickled::Tuple(vec![one.clone(), one]));
    }

    #[test]
    fn a_self_containing_list_is_refused() {
        // l = []; l.append(l)
        let data = b"\x80\x02]q\x00h\x00a.";
        assert!(matches!(load(data, NONE).unwrap_err(), PickleError::TooDeep));
    }

    #[test]
    fn big_integers() {
        // torch's legacy magic number 0x1950a86a20f9469cfc6c as LONG1.
        let data = b"\x80\x02\x8a\x0a\x6c\xfc\x9c\x46\xf9\x20\x6a\xa8\x50\x19.";
        assert_eq!(load(data, NONE).unwrap().0, Pickled::Int(0x1950a86a20f9469cfc6c));
        assert_eq!(load(b"\x80\x02\x8a\x01\xff.", NONE).unwrap().0, Pickled::Int(-1));
        assert_eq!(load(b"I01\n.", NONE).unwrap().0, Pickled::Bool(true));
        assert_eq!(load(b"L-12345678901234567890L\n.", NONE).unwrap().0, Pickled::Int(-12345678901234567890));
    }

    #[test]
    fn persistent_ids_only_when_allowed() {
        let data = b"\x80\x02X\x01\x00\x00\x000Q.";
        assert!(matches!(load(data, NONE).unwrap_err(), PickleError::Malformed { .. }));
        let policy = Policy { globals: &[], persistent_ids: true };
        assert_eq!(load(data, policy).unwrap().0, Pickled::PersistentId(Box::new(s("0"))));
    }

    #[test]
    fn out_of_band_buffers_are_unsupported() {
        let err = load(b"\x80\x05\x97.", NONE).unwrap_err();
        assert!(matches!(err, PickleError::UnsupportedOpcode { opcode: 0x97, name: "NEXT_BUFFER", .. }), "{err}");
    }

    #[test]
    fn the_committed_malicious_pickle_is_refused() {
        // Written by tests/reference/convert_reference.py: a dict whose "model" entry reduces
        // to os.system (the pickle module records it as posix.system on Linux).
        let err = load(&fixture("malicious.pkl"), NONE).unwrap_err();
        assert!(matches!(&err, PickleError::ForbiddenGlobal { global } if global.ends_with(".system")), "{err}");
    }
}
