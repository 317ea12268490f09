//! PLY point clouds: read what MeshLab, Open3D, COLMAP and PCL write (ascii and both binary
//! byte orders, any extra elements and properties); write a plain `x y z [nx ny nz]
//! [red green blue] [scalars]` vertex list that all of them read back.

use crate::cam::shorten;
use crate::{IoError, ParseError, write_atomic};
use std::collections::HashSet;
use std::fmt::Write as _;
use std::path::Path;

/// A point cloud with optional per-point attributes. All attribute vectors have one entry per
/// position (see [`PointCloud::check`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PointCloud {
    pub positions: Vec<[f32; 3]>,
    pub colors: Option<Vec<[u8; 3]>>,
    pub normals: Option<Vec<[f32; 3]>>,
    /// Other per-point properties (confidence, alpha, view count, …), in file order.
    pub scalars: Vec<(String, Vec<f32>)>,
}

impl PointCloud {
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Checks that every attribute has one value per point and that scalar names are usable
    /// as PLY property names (non-empty, no whitespace, distinct, not a standard name).
    pub fn check(&self) -> Result<(), String> {
        let n = self.positions.len();
        if let Some(c) = &self.colors
            && c.len() != n
        {
            return Err(format!("{} colours for {n} points", c.len()));
        }
        if let Some(c) = &self.normals
            && c.len() != n
        {
            return Err(format!("{} normals for {n} points", c.len()));
        }
        let mut names = HashSet::new();
        for (name, v) in &self.scalars {
            if v.len() != n {
                return Err(format!(
                    "scalar '{name}' has {} values for {n} points",
                    v.len()
                ));
            }
            if sanitize(name) != *name {
                return Err(format!(
                    "scalar name '{name}' is not a valid PLY property name (expected a non-empty name without whitespace)"
                ));
            }
            if STANDARD.contains(&name.as_str()) {
                return Err(format!(
                    "scalar name '{name}' clashes with a standard vertex property"
                ));
            }
            if !names.insert(name.as_str()) {
                return Err(format!("scalar name '{name}' is used twice"));
            }
        }
        Ok(())
    }
}

/// Property names the reader maps to positions, normals or colours (so a scalar of that name
/// would not come back as a scalar).
const STANDARD: [&str; 18] = [
    "x",
    "y",
    "z",
    "nx",
    "ny",
    "nz",
    "normal_x",
    "normal_y",
    "normal_z",
    "red",
    "green",
    "blue",
    "r",
    "g",
    "b",
    "diffuse_red",
    "diffuse_green",
    "diffuse_blue",
];

/// How [`encode_ply`] writes the data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlyFormat {
    /// Compact and exact; what every viewer expects for large clouds.
    #[default]
    BinaryLittleEndian,
    /// Human-readable; numbers in shortest round-trip form, so still exact.
    Ascii,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ty {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Ty {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    fn is_float(self) -> bool {
        matches!(self, Self::F32 | Self::F64)
    }

    fn name(self) -> &'static str {
        match self {
            Self::I8 => "char",
            Self::U8 => "uchar",
            Self::I16 => "short",
            Self::U16 => "ushort",
            Self::I32 => "int",
            Self::U32 => "uint",
            Self::F32 => "float",
            Self::F64 => "double",
        }
    }

    /// Integer range, for checking ascii values.
    fn int_range(self) -> (i64, i64) {
        match self {
            Self::I8 => (i8::MIN.into(), i8::MAX.into()),
            Self::U8 => (0, u8::MAX.into()),
            Self::I16 => (i16::MIN.into(), i16::MAX.into()),
            Self::U16 => (0, u16::MAX.into()),
            Self::I32 => (i32::MIN.into(), i32::MAX.into()),
            _ => (0, u32::MAX.into()),
        }
    }
}

#[derive(Debug, Clone)]
enum Prop {
    Scalar { name: String, ty: Ty },
    List { name: String, count: Ty, item: Ty },
}

impl Prop {
    fn name(&self) -> &str {
        match self {
            Self::Scalar { name, .. } | Self::List { name, .. } => name,
        }
    }
}

#[derive(Debug, Clone)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Prop>,
    line: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Encoding {
    Ascii,
    Little,
    Big,
}

struct Header {
    encoding: Encoding,
    elements: Vec<Element>,
    /// Byte offset of the data and the 1-based line it starts on (for ascii).
    data_offset: usize,
    data_line: usize,
}

fn parse_header(bytes: &[u8]) -> Result<Header, ParseError> {
    let mut pos = 0;
    let mut line_no = 0;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        line_no += 1;
        if pos >= bytes.len() {
            return Err(ParseError::at(
                line_no,
                "expected 'end_header', found the end of the file",
            ));
        }
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |i| pos + i);
        let raw = String::from_utf8_lossy(&bytes[pos..end]);
        pos = (end + 1).min(bytes.len());
        let text = raw.trim();
        let words: Vec<&str> = text.split_whitespace().collect();
        if line_no == 1 {
            if text != "ply" {
                return Err(ParseError::at(
                    1,
                    format!("expected 'ply', found '{}'", shorten(text)),
                ));
            }
            continue;
        }
        let err = |m: String| ParseError::at(line_no, m);
        match words.as_slice() {
            [] => {}
            ["comment" | "obj_info", ..] => {}
            ["end_header"] => break,
            ["format", f, _version] => {
                encoding = Some(match *f {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::Little,
                    "binary_big_endian" => Encoding::Big,
                    other => {
                        return Err(err(format!(
                            "expected format ascii, binary_little_endian or binary_big_endian, found '{}'",
                            shorten(other)
                        )));
                    }
                });
            }
            ["element", name, count] => {
                let count = count.parse::<usize>().map_err(|_| {
                    err(format!(
                        "expected the count of element '{}' (a non-negative integer), found '{}'",
                        shorten(name),
                        shorten(count)
                    ))
                })?;
                if elements.iter().any(|e| e.name == *name) {
                    return Err(err(format!(
                        "element '{}' is declared twice",
                        shorten(name)
                    )));
                }
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    props: Vec::new(),
                    line: line_no,
                });
            }
            ["property", rest @ ..] => {
                let Some(el) = elements.last_mut() else {
                    return Err(err("expected 'element' before the first 'property'".into()));
                };
                let type_err = |t: &str| {
                    err(format!(
                        "expected a property type (char uchar short ushort int uint float double), found '{}'",
                        shorten(t)
                    ))
                };
                let prop = match rest {
                    ["list", count, item, name] => {
                        let c = Ty::parse(count).ok_or_else(|| type_err(count))?;
                        if c.is_float() {
                            return Err(err(format!(
                                "expected an integer list count type, found '{count}'"
                            )));
                        }
                        let item = Ty::parse(item).ok_or_else(|| type_err(item))?;
                        Prop::List {
                            name: name.to_string(),
                            count: c,
                            item,
                        }
                    }
                    [ty, name] if *ty != "list" => Prop::Scalar {
                        name: name.to_string(),
                        ty: Ty::parse(ty).ok_or_else(|| type_err(ty))?,
                    },
                    _ => {
                        return Err(err(format!(
                            "expected 'property TYPE NAME' or 'property list COUNT_TYPE ITEM_TYPE NAME', found '{}'",
                            shorten(text)
                        )));
                    }
                };
                if el.props.iter().any(|p| p.name() == prop.name()) {
                    return Err(err(format!(
                        "property '{}' of element '{}' is declared twice",
                        shorten(prop.name()),
                        shorten(&el.name)
                    )));
                }
                el.props.push(prop);
            }
            _ => {
                return Err(err(format!(
                    "expected format, element, property, comment or end_header, found '{}'",
                    shorten(text)
                )));
            }
        }
    }
    let encoding = encoding
        .ok_or_else(|| ParseError::at(2, "expected a 'format' line in the header, found none"))?;
    Ok(Header {
        encoding,
        elements,
        data_offset: pos,
        data_line: line_no + 1,
    })
}

/// Where a vertex property's value goes.
#[derive(Debug, Clone, Copy)]
enum Dest {
    Pos(usize),
    Color(usize, Ty),
    Normal(usize),
    Scalar(usize),
    Skip,
}

/// A source of values: binary bytes or ascii tokens.
trait Values {
    /// Reads one value of type `ty`; `what` describes it for errors.
    fn value(&mut self, ty: Ty, what: &dyn Fn() -> String) -> Result<f64, ParseError>;
    /// Skips `n` values of type `ty` (list items nobody needs).
    fn skip(&mut self, n: usize, ty: Ty, what: &dyn Fn() -> String) -> Result<(), ParseError>;
    /// An upper bound on how many more items of at least `min_size` bytes can follow,
    /// so that counts from the header never drive allocations beyond the data.
    fn capacity_for(&self, count: usize, min_size: usize) -> usize;
    /// Checks that a fixed-size element fits before reading it (a clear "truncated" error).
    fn check_fits(&self, el: &Element, min_size: usize) -> Result<(), ParseError>;
    /// Fails if anything but whitespace is left.
    fn finish(&mut self) -> Result<(), ParseError>;
    /// The current 1-based line, for text.
    fn line(&self) -> Option<usize>;
}

struct Binary<'a> {
    data: &'a [u8],
    pos: usize,
    big: bool,
}

impl Binary<'_> {
    fn take(&mut self, n: usize, what: &dyn Fn() -> String) -> Result<&[u8], ParseError> {
        let left = self.data.len() - self.pos;
        if n > left {
            return Err(ParseError::new(format!(
                "truncated data: {}: expected {n} more bytes, found {left}",
                what()
            )));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
}

macro_rules! num {
    ($t:ty, $b:expr, $big:expr) => {{
        let mut a = [0u8; std::mem::size_of::<$t>()];
        a.copy_from_slice($b);
        if $big {
            <$t>::from_be_bytes(a)
        } else {
            <$t>::from_le_bytes(a)
        }
    }};
}

impl Values for Binary<'_> {
    fn value(&mut self, ty: Ty, what: &dyn Fn() -> String) -> Result<f64, ParseError> {
        let big = self.big;
        let b = self.take(ty.size(), what)?;
        Ok(match ty {
            Ty::I8 => f64::from(num!(i8, b, big)),
            Ty::U8 => f64::from(b[0]),
            Ty::I16 => f64::from(num!(i16, b, big)),
            Ty::U16 => f64::from(num!(u16, b, big)),
            Ty::I32 => f64::from(num!(i32, b, big)),
            Ty::U32 => f64::from(num!(u32, b, big)),
            Ty::F32 => f64::from(num!(f32, b, big)),
            Ty::F64 => num!(f64, b, big),
        })
    }

    fn skip(&mut self, n: usize, ty: Ty, what: &dyn Fn() -> String) -> Result<(), ParseError> {
        let bytes = n.saturating_mul(ty.size());
        self.take(bytes, what).map(|_| ())
    }

    fn capacity_for(&self, count: usize, min_size: usize) -> usize {
        let left = self.data.len() - self.pos;
        count.min(left / min_size.max(1))
    }

    fn check_fits(&self, el: &Element, min_size: usize) -> Result<(), ParseError> {
        let left = self.data.len() - self.pos;
        match el.count.checked_mul(min_size) {
            Some(need) if need <= left => Ok(()),
            need => Err(ParseError::new(format!(
                "truncated data: element '{}' ({} items of at least {min_size} bytes) needs at least {} bytes, found {left}",
                shorten(&el.name),
                el.count,
                need.map_or_else(|| "more than 2^64".to_string(), |n| n.to_string()),
            ))),
        }
    }

    fn line(&self) -> Option<usize> {
        None
    }

    fn finish(&mut self) -> Result<(), ParseError> {
        let rest = &self.data[self.pos..];
        if rest.iter().all(u8::is_ascii_whitespace) {
            Ok(())
        } else {
            Err(ParseError::new(format!(
                "expected the end of the file after the last element, found {} more bytes (do the header counts match the data?)",
                rest.len()
            )))
        }
    }
}

struct Ascii<'a> {
    lines: std::iter::Peekable<std::iter::Enumerate<std::str::Lines<'a>>>,
    tokens: std::str::SplitWhitespace<'a>,
    line: usize,
    first_line: usize,
    len: usize,
}

impl<'a> Ascii<'a> {
    fn new(text: &'a str, first_line: usize) -> Self {
        Self {
            lines: text.lines().enumerate().peekable(),
            tokens: "".split_whitespace(),
            line: first_line,
            first_line,
            len: text.len(),
        }
    }

    fn token(&mut self) -> Option<&'a str> {
        loop {
            if let Some(t) = self.tokens.next() {
                return Some(t);
            }
            let (i, l) = self.lines.next()?;
            self.line = self.first_line + i;
            self.tokens = l.split_whitespace();
        }
    }

    fn need(&mut self, what: &dyn Fn() -> String) -> Result<&'a str, ParseError> {
        match self.token() {
            Some(t) => Ok(t),
            None => Err(ParseError::at(
                self.line,
                format!(
                    "truncated data: expected {}, found the end of the file",
                    what()
                ),
            )),
        }
    }
}

impl Values for Ascii<'_> {
    fn value(&mut self, ty: Ty, what: &dyn Fn() -> String) -> Result<f64, ParseError> {
        let t = self.need(what)?;
        let bad = |line| {
            ParseError::at(
                line,
                format!(
                    "expected a {} for {}, found '{}'",
                    ty.name(),
                    what(),
                    shorten(t)
                ),
            )
        };
        match ty {
            Ty::F32 => t.parse::<f32>().map(f64::from).map_err(|_| bad(self.line)),
            Ty::F64 => t.parse::<f64>().map_err(|_| bad(self.line)),
            _ => {
                // Some writers print integers as "255.0"; accept integral values.
                let v = t
                    .parse::<i64>()
                    .ok()
                    .map(|v| v as f64)
                    .or_else(|| t.parse::<f64>().ok().filter(|v| v.fract() == 0.0))
                    .ok_or_else(|| bad(self.line))?;
                let (lo, hi) = ty.int_range();
                if v < lo as f64 || v > hi as f64 {
                    return Err(ParseError::at(
                        self.line,
                        format!(
                            "expected a {} ({lo}..={hi}) for {}, found '{}'",
                            ty.name(),
                            what(),
                            shorten(t)
                        ),
                    ));
                }
                Ok(v)
            }
        }
    }

    fn skip(&mut self, n: usize, ty: Ty, what: &dyn Fn() -> String) -> Result<(), ParseError> {
        for _ in 0..n {
            self.value(ty, what)?;
        }
        Ok(())
    }

    fn capacity_for(&self, count: usize, min_size: usize) -> usize {
        // Every ascii value takes at least two bytes (a digit and a separator).
        count.min(self.len / (2 * min_size.max(1)))
    }

    fn check_fits(&self, _el: &Element, _min_size: usize) -> Result<(), ParseError> {
        Ok(())
    }

    fn line(&self) -> Option<usize> {
        Some(self.line)
    }

    fn finish(&mut self) -> Result<(), ParseError> {
        match self.token() {
            None => Ok(()),
            Some(t) => Err(ParseError::at(
                self.line,
                format!(
                    "expected the end of the file after the last element, found '{}' (do the header counts match the data?)",
                    shorten(t)
                ),
            )),
        }
    }
}

/// Fixed bytes per item (scalars and list counts); the least an item can take.
fn min_item_size(el: &Element) -> usize {
    el.props
        .iter()
        .map(|p| match p {
            Prop::Scalar { ty, .. } => ty.size(),
            Prop::List { count, .. } => count.size(),
        })
        .sum()
}

fn list_len(v: f64, what: &dyn Fn() -> String, line: Option<usize>) -> Result<usize, ParseError> {
    if v >= 0.0 && v <= u32::MAX as f64 {
        Ok(v as usize)
    } else {
        Err(ParseError {
            line,
            message: format!(
                "expected a non-negative list length for {}, found {v}",
                what()
            ),
        })
    }
}

/// Reads (and drops) one element that is not the vertex list.
fn skip_element(r: &mut dyn Values, el: &Element) -> Result<(), ParseError> {
    if el.props.is_empty() {
        return Ok(());
    }
    let min = min_item_size(el);
    r.check_fits(el, min)?;
    for i in 0..el.count {
        for p in &el.props {
            let what = || format!("property '{}' of {} {i}", p.name(), el.name);
            match p {
                Prop::Scalar { ty, .. } => {
                    r.value(*ty, &what)?;
                }
                Prop::List { count, item, .. } => {
                    let n = list_len(r.value(*count, &what)?, &what, r.line())?;
                    r.skip(n, *item, &what)?;
                }
            }
        }
    }
    Ok(())
}

fn color_u8(v: f64, ty: Ty) -> u8 {
    let scaled = match ty {
        Ty::F32 | Ty::F64 => v * 255.0,
        Ty::U16 | Ty::I16 => v / 257.0,
        _ => v,
    };
    // NaN clamps to 0 through the saturating cast.
    scaled.round().clamp(0.0, 255.0) as u8
}

/// Maps vertex properties to destinations; colours and normals only when all three exist.
fn vertex_plan(el: &Element) -> Result<(Vec<Dest>, bool, bool, Vec<String>), ParseError> {
    let find = |names: &[&str]| {
        el.props
            .iter()
            .position(|p| matches!(p, Prop::Scalar { name, .. } if names.contains(&name.as_str())))
    };
    let pos = [find(&["x"]), find(&["y"]), find(&["z"])];
    for (p, axis) in pos.iter().zip(["x", "y", "z"]) {
        if p.is_none() {
            return Err(ParseError::at(
                el.line,
                format!("element 'vertex' has no scalar property '{axis}': expected x, y and z"),
            ));
        }
    }
    let col = [
        find(&["red", "diffuse_red", "r"]),
        find(&["green", "diffuse_green", "g"]),
        find(&["blue", "diffuse_blue", "b"]),
    ];
    let nor = [
        find(&["nx", "normal_x"]),
        find(&["ny", "normal_y"]),
        find(&["nz", "normal_z"]),
    ];
    let has_col = col.iter().all(Option::is_some);
    let has_nor = nor.iter().all(Option::is_some);
    let mut plan = vec![Dest::Skip; el.props.len()];
    let mut scalars = Vec::new();
    for (i, p) in el.props.iter().enumerate() {
        let Prop::Scalar { name, ty } = p else {
            continue;
        };
        plan[i] = if let Some(a) = pos.iter().position(|&q| q == Some(i)) {
            Dest::Pos(a)
        } else if let Some(a) = col.iter().position(|&q| has_col && q == Some(i)) {
            Dest::Color(a, *ty)
        } else if let Some(a) = nor.iter().position(|&q| has_nor && q == Some(i)) {
            Dest::Normal(a)
        } else {
            scalars.push(name.clone());
            Dest::Scalar(scalars.len() - 1)
        };
    }
    Ok((plan, has_col, has_nor, scalars))
}

fn read_vertices(r: &mut dyn Values, el: &Element) -> Result<PointCloud, ParseError> {
    let (plan, has_col, has_nor, names) = vertex_plan(el)?;
    let min = min_item_size(el);
    r.check_fits(el, min)?;
    // Bounded by the data length, so a lying header cannot make us allocate much more than
    // the file's size.
    let cap = r.capacity_for(el.count, min);
    let mut positions = Vec::with_capacity(cap);
    let mut colors = has_col.then(|| Vec::with_capacity(cap));
    let mut normals = has_nor.then(|| Vec::with_capacity(cap));
    let mut scalars: Vec<Vec<f32>> = names.iter().map(|_| Vec::with_capacity(cap)).collect();
    for i in 0..el.count {
        let (mut p, mut c, mut n) = ([0f32; 3], [0u8; 3], [0f32; 3]);
        for (prop, dest) in el.props.iter().zip(&plan) {
            let what = || format!("property '{}' of vertex {i}", prop.name());
            match (prop, *dest) {
                (Prop::List { count, item, .. }, _) => {
                    let len = list_len(r.value(*count, &what)?, &what, r.line())?;
                    r.skip(len, *item, &what)?;
                }
                (Prop::Scalar { ty, .. }, d) => {
                    let v = r.value(*ty, &what)?;
                    match d {
                        Dest::Pos(a) => p[a] = v as f32,
                        Dest::Color(a, t) => c[a] = color_u8(v, t),
                        Dest::Normal(a) => n[a] = v as f32,
                        Dest::Scalar(k) => {
                            if let Some(s) = scalars.get_mut(k) {
                                s.push(v as f32);
                            }
                        }
                        Dest::Skip => {}
                    }
                }
            }
        }
        positions.push(p);
        if let Some(cs) = colors.as_mut() {
            cs.push(c);
        }
        if let Some(ns) = normals.as_mut() {
            ns.push(n);
        }
    }
    Ok(PointCloud {
        positions,
        colors,
        normals,
        scalars: names.into_iter().zip(scalars).collect(),
    })
}

/// Parses a PLY file: the `vertex` element becomes the cloud, every other element is read
/// (so truncation is caught) and dropped.
pub fn parse_ply(bytes: &[u8]) -> Result<PointCloud, ParseError> {
    let h = parse_header(bytes)?;
    let data = &bytes[h.data_offset..];
    let Some(vi) = h.elements.iter().position(|e| e.name == "vertex") else {
        return Err(ParseError::at(
            h.data_line - 1,
            "expected an element 'vertex' in the header, found none",
        ));
    };
    let text;
    let mut ascii;
    let mut binary;
    let r: &mut dyn Values = match h.encoding {
        Encoding::Ascii => {
            text = std::str::from_utf8(data).map_err(|e| {
                let line = h.data_line
                    + data[..e.valid_up_to()]
                        .iter()
                        .filter(|&&b| b == b'\n')
                        .count();
                ParseError::at(line, "expected ascii numbers, found non-text bytes")
            })?;
            ascii = Ascii::new(text, h.data_line);
            &mut ascii
        }
        Encoding::Little | Encoding::Big => {
            binary = Binary {
                data,
                pos: 0,
                big: h.encoding == Encoding::Big,
            };
            &mut binary
        }
    };
    let mut cloud = None;
    for (i, el) in h.elements.iter().enumerate() {
        if i == vi {
            cloud = Some(read_vertices(r, el)?);
        } else {
            skip_element(r, el)?;
        }
    }
    r.finish()?;
    cloud.ok_or_else(|| ParseError::new("internal error: vertex element not read"))
}

/// Reads a PLY file.
pub fn read_ply(path: &Path) -> Result<PointCloud, IoError> {
    let bytes = crate::error::read_bytes(path)?;
    parse_ply(&bytes).map_err(|e| IoError::parse(path, e))
}

/// A usable property name: whitespace becomes `_`, an empty name becomes `scalar`.
fn sanitize(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_whitespace() || c.is_control() {
                '_'
            } else {
                c
            }
        })
        .collect();
    if s.is_empty() { "scalar".into() } else { s }
}

/// Encodes a cloud. Never fails: attributes shorter than `positions` are padded with zeros and
/// bad scalar names are made valid (unique, no whitespace); [`write_ply`] refuses such clouds
/// instead (see [`PointCloud::check`]).
pub fn encode_ply(cloud: &PointCloud, format: PlyFormat) -> Vec<u8> {
    let n = cloud.positions.len();
    let mut used: HashSet<String> = STANDARD.iter().map(|s| s.to_string()).collect();
    let names: Vec<String> = cloud
        .scalars
        .iter()
        .map(|(name, _)| {
            let base = sanitize(name);
            let mut candidate = base.clone();
            let mut k = 1;
            while !used.insert(candidate.clone()) {
                k += 1;
                candidate = format!("{base}_{k}");
            }
            candidate
        })
        .collect();
    let mut h = String::from("ply\n");
    h.push_str(match format {
        PlyFormat::BinaryLittleEndian => "format binary_little_endian 1.0\n",
        PlyFormat::Ascii => "format ascii 1.0\n",
    });
    let _ = writeln!(h, "comment written by awmvs\nelement vertex {n}");
    h.push_str("property float x\nproperty float y\nproperty float z\n");
    if cloud.normals.is_some() {
        h.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if cloud.colors.is_some() {
        h.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    for name in &names {
        let _ = writeln!(h, "property float {name}");
    }
    h.push_str("end_header\n");
    let mut out = h.into_bytes();
    let normal = |i: usize| {
        cloud
            .normals
            .as_ref()
            .map(|v| v.get(i).copied().unwrap_or_default())
    };
    let color = |i: usize| {
        cloud
            .colors
            .as_ref()
            .map(|v| v.get(i).copied().unwrap_or_default())
    };
    let scalar = |k: usize, i: usize| cloud.scalars[k].1.get(i).copied().unwrap_or(0.0);
    match format {
        PlyFormat::BinaryLittleEndian => {
            let per_point = 12
                + 12 * usize::from(cloud.normals.is_some())
                + 3 * usize::from(cloud.colors.is_some())
                + 4 * names.len();
            out.reserve(n * per_point);
            for (i, p) in cloud.positions.iter().enumerate() {
                p.iter()
                    .for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
                if let Some(nv) = normal(i) {
                    nv.iter()
                        .for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
                }
                if let Some(c) = color(i) {
                    out.extend_from_slice(&c);
                }
                for k in 0..names.len() {
                    out.extend_from_slice(&scalar(k, i).to_le_bytes());
                }
            }
        }
        PlyFormat::Ascii => {
            let mut s = String::new();
            for (i, p) in cloud.positions.iter().enumerate() {
                s.clear();
                let _ = write!(s, "{} {} {}", p[0], p[1], p[2]);
                if let Some(nv) = normal(i) {
                    let _ = write!(s, " {} {} {}", nv[0], nv[1], nv[2]);
                }
                if let Some(c) = color(i) {
                    let _ = write!(s, " {} {} {}", c[0], c[1], c[2]);
                }
                for k in 0..names.len() {
                    let _ = write!(s, " {}", scalar(k, i));
                }
                s.push('\n');
                out.extend_from_slice(s.as_bytes());
            }
        }
    }
    out
}

/// Writes a PLY file atomically; refuses inconsistent clouds (see [`PointCloud::check`]).
pub fn write_ply(path: &Path, cloud: &PointCloud, format: PlyFormat) -> Result<(), IoError> {
    cloud.check().map_err(|m| IoError::invalid(path, m))?;
    let bytes = encode_ply(cloud, format);
    write_atomic(path, |w| w.write_all(&bytes))
}

#[cfg(test)]
mod tests;
