//! The subset of MATLAB's MAT v5 format (also written by MATLAB's `-v6`/`-v7` and by
//! `scipy.io.savemat`) that the DTU evaluation files need: numeric and logical arrays of any
//! rank, stored plainly or in zlib-compressed elements, in either byte order.
//!
//! Why our own reader: DTU ships its observability masks and ground planes only as `.mat`
//! files, and asking every user for a one-time Python conversion is a step that gets lost.
//! Cells, structs, strings, sparse and complex arrays are skipped (listed as
//! [`MatData::Unsupported`]), which is enough for `ObsMask{scan}_10.mat` (ObsMask, BB, Res) and
//! `Plane{scan}.mat` (P). MAT v7.3 files are HDF5 and are refused with a hint.
//!
//! Layout (MathWorks "MAT-File Format", R2024): a 128-byte header (116 bytes of text, 8 bytes
//! of subsystem offset, a u16 version 0x0100 and the two characters "IM" written as a u16,
//! which read back as "IM" in a little-endian file and "MI" in a big-endian one), then data
//! elements: a tag (u32 type, u32 byte count; or, when the upper half of the first u32 is
//! non-zero, a "small" element with type and count packed in it and up to 4 bytes of data
//! in the second word), the data, and padding to 8 bytes. A miMATRIX element holds
//! sub-elements: array flags, dimensions, name, real part (in any numeric storage type: MATLAB
//! stores a double array of small integers as miUINT8), optional imaginary part.

use crate::EvalError;
use std::io::Read;
use std::path::Path;

const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;

/// Largest decompressed element we accept (a DTU ObsMask is well under 100 MB); guards
/// against a corrupt or hostile stream inflating without bound.
const MAX_INFLATED_BYTES: u64 = 1 << 32;

/// MATLAB array classes (`mxCLASS_ID`), as stored in the array flags.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MatClass {
    Cell,
    Struct,
    Object,
    Char,
    Sparse,
    Double,
    Single,
    Int8,
    Uint8,
    Int16,
    Uint16,
    Int32,
    Uint32,
    Int64,
    Uint64,
    Other(u8),
}

impl MatClass {
    fn from_id(id: u8) -> Self {
        match id {
            1 => Self::Cell,
            2 => Self::Struct,
            3 => Self::Object,
            4 => Self::Char,
            5 => Self::Sparse,
            6 => Self::Double,
            7 => Self::Single,
            8 => Self::Int8,
            9 => Self::Uint8,
            10 => Self::Int16,
            11 => Self::Uint16,
            12 => Self::Int32,
            13 => Self::Uint32,
            14 => Self::Int64,
            15 => Self::Uint64,
            other => Self::Other(other),
        }
    }

    fn is_numeric(self) -> bool {
        matches!(
            self,
            Self::Double
                | Self::Single
                | Self::Int8
                | Self::Uint8
                | Self::Int16
                | Self::Uint16
                | Self::Int32
                | Self::Uint32
                | Self::Int64
                | Self::Uint64
        )
    }
}

/// The values of an array, in MATLAB's column-major order (first index fastest).
#[derive(Debug, Clone, PartialEq)]
pub enum MatData {
    /// Stored as miUINT8 (logical masks, uint8 arrays, and small-integer doubles saved by
    /// MATLAB); kept as bytes so a 3-D mask costs one byte per voxel.
    U8(Vec<u8>),
    /// Any other numeric storage type, converted exactly (integers up to 2^53) to f64.
    F64(Vec<f64>),
    /// A class this reader skips (cell, struct, char, sparse, complex …).
    Unsupported(String),
}

/// One top-level variable of a MAT file.
#[derive(Debug, Clone, PartialEq)]
pub struct MatVar {
    pub name: String,
    pub class: MatClass,
    /// MATLAB's logical flag (a `logical` array, stored as uint8).
    pub logical: bool,
    /// Dimensions as MATLAB reports them (at least 2).
    pub dims: Vec<usize>,
    pub data: MatData,
}

impl MatVar {
    /// Number of elements (the product of the dimensions).
    pub fn len(&self) -> usize {
        self.dims.iter().product()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The values as f64, column-major; `None` for unsupported classes.
    pub fn to_f64(&self) -> Option<Vec<f64>> {
        match &self.data {
            MatData::U8(v) => Some(v.iter().map(|&b| f64::from(b)).collect()),
            MatData::F64(v) => Some(v.clone()),
            MatData::Unsupported(_) => None,
        }
    }
}

#[derive(Clone, Copy)]
enum Endian {
    Little,
    Big,
}

struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    endian: Endian,
}

/// One data element: its type and payload.
struct Element<'a> {
    ty: u32,
    data: &'a [u8],
}

impl<'a> Reader<'a> {
    fn u32_at(&self, at: usize) -> Result<u32, String> {
        let b: [u8; 4] = self
            .bytes
            .get(at..at + 4)
            .and_then(|s| s.try_into().ok())
            .ok_or_else(|| format!("truncated: expected 4 bytes at offset {at}"))?;
        Ok(match self.endian {
            Endian::Little => u32::from_le_bytes(b),
            Endian::Big => u32::from_be_bytes(b),
        })
    }

    fn at_end(&self) -> bool {
        self.pos >= self.bytes.len()
    }

    /// The next element; `pad` says whether the data is padded to 8 bytes (every element
    /// except a top-level miCOMPRESSED one, whose byte count is the exact stream length).
    fn element(&mut self) -> Result<Element<'a>, String> {
        let start = self.pos;
        let w0 = self.u32_at(start)?;
        if w0 >> 16 != 0 {
            // Small data element: type in the low half, byte count in the high half.
            let (ty, n) = (w0 & 0xffff, (w0 >> 16) as usize);
            if n > 4 {
                return Err(format!(
                    "small data element at offset {start} claims {n} bytes; expected at most 4"
                ));
            }
            let data = self
                .bytes
                .get(start + 4..start + 4 + n)
                .ok_or_else(|| format!("truncated small data element at offset {start}"))?;
            self.pos = start + 8;
            return Ok(Element { ty, data });
        }
        let n = self.u32_at(start + 4)? as usize;
        let end = start
            .checked_add(8 + n)
            .filter(|&e| e <= self.bytes.len())
            .ok_or_else(|| {
                format!(
                    "truncated: element at offset {start} claims {n} bytes, {} remain",
                    self.bytes.len().saturating_sub(start + 8)
                )
            })?;
        let data = &self.bytes[start + 8..end];
        self.pos = if w0 == MI_COMPRESSED {
            end
        } else {
            // Padding to 8 bytes; the last element of a stream may omit it.
            end.div_ceil(8) * 8
        };
        Ok(Element { ty: w0, data })
    }
}

fn type_name(ty: u32) -> String {
    match ty {
        MI_INT8 => "miINT8".into(),
        MI_UINT8 => "miUINT8".into(),
        MI_INT16 => "miINT16".into(),
        MI_UINT16 => "miUINT16".into(),
        MI_INT32 => "miINT32".into(),
        MI_UINT32 => "miUINT32".into(),
        MI_SINGLE => "miSINGLE".into(),
        MI_DOUBLE => "miDOUBLE".into(),
        MI_INT64 => "miINT64".into(),
        MI_UINT64 => "miUINT64".into(),
        MI_MATRIX => "miMATRIX".into(),
        MI_COMPRESSED => "miCOMPRESSED".into(),
        other => format!("type {other}"),
    }
}

/// Decodes a numeric payload; `None` for a non-numeric storage type.
fn numeric(ty: u32, data: &[u8], endian: Endian) -> Option<MatData> {
    macro_rules! conv {
        ($t:ty, $n:expr) => {
            data.chunks_exact($n)
                .map(|c| {
                    let mut b = [0u8; $n];
                    b.copy_from_slice(c);
                    (match endian {
                        Endian::Little => <$t>::from_le_bytes(b),
                        Endian::Big => <$t>::from_be_bytes(b),
                    }) as f64
                })
                .collect::<Vec<f64>>()
        };
    }
    Some(match ty {
        MI_UINT8 => MatData::U8(data.to_vec()),
        MI_INT8 => MatData::F64(data.iter().map(|&b| f64::from(b as i8)).collect()),
        MI_INT16 => MatData::F64(conv!(i16, 2)),
        MI_UINT16 => MatData::F64(conv!(u16, 2)),
        MI_INT32 => MatData::F64(conv!(i32, 4)),
        MI_UINT32 => MatData::F64(conv!(u32, 4)),
        MI_SINGLE => MatData::F64(conv!(f32, 4)),
        MI_DOUBLE => MatData::F64(conv!(f64, 8)),
        MI_INT64 => MatData::F64(conv!(i64, 8)),
        MI_UINT64 => MatData::F64(conv!(u64, 8)),
        _ => return None,
    })
}

fn storage_size(ty: u32) -> Option<usize> {
    match ty {
        MI_INT8 | MI_UINT8 => Some(1),
        MI_INT16 | MI_UINT16 => Some(2),
        MI_INT32 | MI_UINT32 | MI_SINGLE => Some(4),
        MI_DOUBLE | MI_INT64 | MI_UINT64 => Some(8),
        _ => None,
    }
}

/// Parses the body of a miMATRIX element.
fn parse_matrix(data: &[u8], endian: Endian) -> Result<MatVar, String> {
    let mut r = Reader {
        bytes: data,
        pos: 0,
        endian,
    };
    let flags = r.element()?;
    if flags.ty != MI_UINT32 || flags.data.len() != 8 {
        return Err(format!(
            "array flags: expected 8 bytes of miUINT32, found {} bytes of {}",
            flags.data.len(),
            type_name(flags.ty)
        ));
    }
    let f0 = Reader {
        bytes: flags.data,
        pos: 0,
        endian,
    }
    .u32_at(0)?;
    let class = MatClass::from_id((f0 & 0xff) as u8);
    let logical = f0 & 0x200 != 0;
    let complex = f0 & 0x800 != 0;

    let dims_el = r.element()?;
    if dims_el.ty != MI_INT32 || dims_el.data.len() % 4 != 0 || dims_el.data.len() < 8 {
        return Err(format!(
            "dimensions: expected at least 2 miINT32 values, found {} bytes of {}",
            dims_el.data.len(),
            type_name(dims_el.ty)
        ));
    }
    let dr = Reader {
        bytes: dims_el.data,
        pos: 0,
        endian,
    };
    let mut dims = Vec::with_capacity(dims_el.data.len() / 4);
    for i in 0..dims_el.data.len() / 4 {
        let d = dr.u32_at(4 * i)? as i32;
        if d < 0 {
            return Err(format!("dimension {i} is negative ({d})"));
        }
        dims.push(d as usize);
    }
    let numel = dims
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or("the dimensions overflow")?;

    let name_el = r.element()?;
    if name_el.ty != MI_INT8 && name_el.ty != MI_UINT8 {
        return Err(format!(
            "array name: expected miINT8, found {}",
            type_name(name_el.ty)
        ));
    }
    let name = String::from_utf8_lossy(name_el.data)
        .trim_end_matches('\0')
        .to_string();

    let unsupported = |why: String| MatVar {
        name: name.clone(),
        class,
        logical,
        dims: dims.clone(),
        data: MatData::Unsupported(why),
    };
    if !class.is_numeric() {
        return Ok(unsupported(format!("{class:?} arrays are not read")));
    }
    if complex {
        return Ok(unsupported("complex arrays are not read".into()));
    }
    if r.at_end() && numel == 0 {
        return Ok(MatVar {
            name,
            class,
            logical,
            dims,
            data: MatData::F64(Vec::new()),
        });
    }
    let real = r.element()?;
    let size = storage_size(real.ty).ok_or_else(|| {
        format!(
            "variable '{name}': real part stored as {}, expected a numeric type",
            type_name(real.ty)
        )
    })?;
    if real.data.len() != numel * size {
        return Err(format!(
            "variable '{name}': dimensions {dims:?} need {numel} values, the real part holds {} bytes of {}",
            real.data.len(),
            type_name(real.ty)
        ));
    }
    let data = numeric(real.ty, real.data, endian)
        .ok_or_else(|| format!("variable '{name}': unreadable {}", type_name(real.ty)))?;
    Ok(MatVar {
        name,
        class,
        logical,
        dims,
        data,
    })
}

fn inflate(data: &[u8]) -> Result<Vec<u8>, String> {
    let mut out = Vec::new();
    flate2::read::ZlibDecoder::new(data)
        .take(MAX_INFLATED_BYTES)
        .read_to_end(&mut out)
        .map_err(|e| format!("miCOMPRESSED element: invalid zlib stream ({e})"))?;
    Ok(out)
}

/// Parses a whole MAT v5 file in memory. Variables of unsupported classes are returned with
/// [`MatData::Unsupported`], so that a caller can say why a variable it needs is unusable.
pub fn parse_mat(bytes: &[u8]) -> Result<Vec<MatVar>, String> {
    if bytes.len() < 128 {
        return Err(format!(
            "expected a MAT v5 file (a 128-byte header), found {} bytes",
            bytes.len()
        ));
    }
    let text = String::from_utf8_lossy(&bytes[..116]);
    if text.contains("7.3 MAT-file") || bytes.get(512..520) == Some(b"\x89HDF\r\n\x1a\n") {
        return Err(
            "this is a MAT v7.3 (HDF5) file, which is not read; re-save it in MATLAB with save(..., '-v7') or with scipy.io.savemat".into(),
        );
    }
    let endian = match &bytes[126..128] {
        b"IM" => Endian::Little,
        b"MI" => Endian::Big,
        other => {
            return Err(format!(
                "expected the MAT v5 endian indicator 'IM' or 'MI' at byte 126, found {other:?} (a MAT v4 file or not a MAT file)"
            ));
        }
    };
    let mut r = Reader {
        bytes,
        pos: 128,
        endian,
    };
    let mut vars = Vec::new();
    // A trailing partial tag (< 8 bytes) is padding, not an element.
    while r.pos + 8 <= bytes.len() {
        let el = r.element()?;
        match el.ty {
            MI_MATRIX => vars.push(parse_matrix(el.data, endian)?),
            MI_COMPRESSED => {
                let inflated = inflate(el.data)?;
                let mut inner = Reader {
                    bytes: &inflated,
                    pos: 0,
                    endian,
                };
                let el = inner.element()?;
                if el.ty != MI_MATRIX {
                    return Err(format!(
                        "miCOMPRESSED element holds {}, expected miMATRIX",
                        type_name(el.ty)
                    ));
                }
                vars.push(parse_matrix(el.data, endian)?);
            }
            // Other top-level elements (e.g. subsystem data) carry no variables we need.
            _ => {}
        }
    }
    // Fewer than 8 bytes left: zero padding is fine, anything else is a cut-off tag.
    if bytes
        .get(r.pos..)
        .is_some_and(|rest| rest.iter().any(|&b| b != 0))
    {
        return Err(format!(
            "truncated: {} stray bytes at offset {} where a data element was expected",
            bytes.len() - r.pos,
            r.pos
        ));
    }
    Ok(vars)
}

/// Reads a MAT v5 file; errors name the file.
pub fn read_mat(path: &Path) -> Result<Vec<MatVar>, EvalError> {
    let bytes = std::fs::read(path).map_err(|e| awmvs_io::IoError::io(path, e))?;
    parse_mat(&bytes).map_err(|m| EvalError::mat(path, m))
}

/// The variable `name` of a parsed file, with a clear error naming the file, the variable
/// and the variables present when it is missing or unreadable.
pub fn find_var<'a>(path: &Path, vars: &'a [MatVar], name: &str) -> Result<&'a MatVar, EvalError> {
    let var = vars.iter().find(|v| v.name == name).ok_or_else(|| {
        let present: Vec<&str> = vars.iter().map(|v| v.name.as_str()).collect();
        EvalError::mat(
            path,
            format!("expected a variable '{name}', found only {present:?}"),
        )
    })?;
    if let MatData::Unsupported(why) = &var.data {
        return Err(EvalError::mat(
            path,
            format!("variable '{name}' is unreadable: {why}; expected a numeric array"),
        ));
    }
    Ok(var)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A minimal little-endian file with one uncompressed 1x2 double named `a`.
    fn tiny(endian_mark: &[u8; 2], big: bool) -> Vec<u8> {
        let mut f = vec![b' '; 116];
        f[..19].copy_from_slice(b"MATLAB 5.0 MAT-file");
        f.extend_from_slice(&[0; 8]);
        let w16 = |v: u16| {
            if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        };
        let w32 = |v: u32| {
            if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        };
        f.extend_from_slice(&w16(0x0100));
        f.extend_from_slice(endian_mark);
        let mut m = Vec::new();
        m.extend_from_slice(&w32(MI_UINT32));
        m.extend_from_slice(&w32(8));
        m.extend_from_slice(&w32(6)); // double class
        m.extend_from_slice(&w32(0));
        m.extend_from_slice(&w32(MI_INT32));
        m.extend_from_slice(&w32(8));
        m.extend_from_slice(&w32(1));
        m.extend_from_slice(&w32(2));
        // small element name "a"
        m.extend_from_slice(&w32((1 << 16) | MI_INT8));
        m.extend_from_slice(&[b'a', 0, 0, 0]);
        m.extend_from_slice(&w32(MI_DOUBLE));
        m.extend_from_slice(&w32(16));
        for v in [1.5f64, -2.0] {
            m.extend_from_slice(&if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            });
        }
        f.extend_from_slice(&w32(MI_MATRIX));
        f.extend_from_slice(&w32(m.len() as u32));
        f.extend_from_slice(&m);
        f
    }

    #[test]
    fn both_byte_orders() {
        for (mark, big) in [(b"IM", false), (b"MI", true)] {
            let vars = parse_mat(&tiny(mark, big)).unwrap();
            assert_eq!(vars.len(), 1);
            assert_eq!(vars[0].name, "a");
            assert_eq!(vars[0].dims, vec![1, 2]);
            assert_eq!(vars[0].data, MatData::F64(vec![1.5, -2.0]));
        }
    }

    #[test]
    fn truncation_and_bad_headers_are_errors() {
        let f = tiny(b"IM", false);
        for cut in [0, 100, 130, 140, f.len() - 3] {
            assert!(parse_mat(&f[..cut]).is_err(), "cut at {cut}");
        }
        let mut bad = f.clone();
        bad[126..128].copy_from_slice(b"XX");
        let e = parse_mat(&bad).unwrap_err();
        assert!(e.contains("endian"), "{e}");
        let mut v73 = f;
        v73[..19].copy_from_slice(b"MATLAB 7.3 MAT-file");
        assert!(parse_mat(&v73).unwrap_err().contains("v7.3"));
    }

    #[test]
    fn corrupt_compressed_stream_is_an_error() {
        let mut f = tiny(b"IM", false);
        f.truncate(128);
        f.extend_from_slice(&MI_COMPRESSED.to_le_bytes());
        f.extend_from_slice(&4u32.to_le_bytes());
        f.extend_from_slice(&[1, 2, 3, 4]);
        assert!(parse_mat(&f).unwrap_err().contains("zlib"));
    }
}
