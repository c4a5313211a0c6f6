//! Reading typed voxel data from a byte stream into native-dtype storage with at most the
//! volume's size plus a small buffer of memory.

use std::io::Read;
use std::path::Path;

use raysplit::VolumeData;

use crate::{IoError, Result};

/// Element types found in volume files. Types the core does not store natively are
/// converted while reading: int8 → int16, 32/64-bit integers → float64.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scalar {
    /// signed 8-bit
    I8,
    /// unsigned 8-bit
    U8,
    /// signed 16-bit
    I16,
    /// unsigned 16-bit
    U16,
    /// signed 32-bit
    I32,
    /// unsigned 32-bit
    U32,
    /// signed 64-bit
    I64,
    /// unsigned 64-bit
    U64,
    /// 32-bit float
    F32,
    /// 64-bit float
    F64,
}

impl Scalar {
    /// Bytes per element in the file.
    pub fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::I64 | Scalar::U64 | Scalar::F64 => 8,
        }
    }
}

/// Total element count of `dims`, refusing overflow and sizes beyond what this machine could
/// hold (so an absurd header fails with a message instead of an allocation abort).
pub fn checked_count(path: &Path, field: &str, dims: [usize; 3], elem: usize) -> Result<usize> {
    let n = dims
        .iter()
        .try_fold(1usize, |a, &b| a.checked_mul(b))
        .filter(|n| n.checked_mul(elem.max(8)).is_some())
        .ok_or_else(|| IoError::format(path, field, format!("{dims:?} overflows")))?;
    let bytes = n as u128 * elem.max(1) as u128;
    if let Some(mem) = total_memory() {
        if bytes > u128::from(mem) {
            return Err(IoError::format(
                path,
                field,
                format!("{dims:?} needs {} GiB, more than this machine's {} GiB of memory", bytes >> 30, mem >> 30),
            ));
        }
    }
    Ok(n)
}

fn total_memory() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = s.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

fn alloc<T: Clone + Default>(path: &Path, n: usize) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| IoError::format(path, "sizes", format!("cannot allocate {n} voxels")))?;
    v.resize(n, T::default());
    Ok(v)
}

fn read_full(path: &Path, r: &mut impl Read, buf: &mut [u8], expected: usize, done: usize) -> Result<()> {
    let mut off = 0;
    while off < buf.len() {
        match r.read(&mut buf[off..]) {
            Ok(0) => {
                return Err(IoError::format(
                    path,
                    "data",
                    format!("truncated: {} of {expected} bytes of voxel data present", done + off),
                ))
            }
            Ok(k) => off += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(IoError::format(path, "data", format!("cannot read voxel data: {e}"))),
        }
    }
    Ok(())
}

fn native<T: bytemuck::Pod + Default>(
    path: &Path,
    r: &mut impl Read,
    n: usize,
    swap: bool,
    swap_fn: fn(T) -> T,
) -> Result<Vec<T>> {
    let mut v: Vec<T> = alloc(path, n)?;
    let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut v);
    let total = bytes.len();
    read_full(path, r, bytes, total, 0)?;
    if swap {
        for x in &mut v {
            *x = swap_fn(*x);
        }
    }
    Ok(v)
}

fn converted<T: Clone + Default, const N: usize>(
    path: &Path,
    r: &mut impl Read,
    n: usize,
    big: bool,
    f: impl Fn([u8; N], bool) -> T,
) -> Result<Vec<T>> {
    let mut out: Vec<T> = alloc(path, n)?;
    let mut chunk = vec![0u8; N * 65536];
    let total = n * N;
    let mut done = 0;
    for block in out.chunks_mut(65536) {
        let bytes = &mut chunk[..block.len() * N];
        read_full(path, r, bytes, total, done * N)?;
        for (o, c) in block.iter_mut().zip(bytes.chunks_exact(N)) {
            let mut a = [0u8; N];
            a.copy_from_slice(c);
            *o = f(a, big);
        }
        done += block.len();
    }
    Ok(out)
}

/// Reads `n` elements of type `ty` (big- or little-endian) into native storage.
pub fn read_samples(path: &Path, r: &mut impl Read, ty: Scalar, n: usize, big: bool) -> Result<VolumeData> {
    let swap = big != cfg!(target_endian = "big");
    Ok(match ty {
        Scalar::U8 => native::<u8>(path, r, n, false, |x| x)?.into(),
        Scalar::U16 => native::<u16>(path, r, n, swap, u16::swap_bytes)?.into(),
        Scalar::I16 => native::<i16>(path, r, n, swap, i16::swap_bytes)?.into(),
        Scalar::F32 => native::<f32>(path, r, n, swap, |x| f32::from_bits(x.to_bits().swap_bytes()))?.into(),
        Scalar::F64 => native::<f64>(path, r, n, swap, |x| f64::from_bits(x.to_bits().swap_bytes()))?.into(),
        Scalar::I8 => converted::<i16, 1>(path, r, n, big, |b, _| i16::from(b[0] as i8))?.into(),
        Scalar::I32 => converted::<f64, 4>(path, r, n, big, |b, be| {
            f64::from(if be { i32::from_be_bytes(b) } else { i32::from_le_bytes(b) })
        })?
        .into(),
        Scalar::U32 => converted::<f64, 4>(path, r, n, big, |b, be| {
            f64::from(if be { u32::from_be_bytes(b) } else { u32::from_le_bytes(b) })
        })?
        .into(),
        #[allow(clippy::cast_precision_loss)]
        Scalar::I64 => converted::<f64, 8>(path, r, n, big, |b, be| {
            (if be { i64::from_be_bytes(b) } else { i64::from_le_bytes(b) }) as f64
        })?
        .into(),
        #[allow(clippy::cast_precision_loss)]
        Scalar::U64 => converted::<f64, 8>(path, r, n, big, |b, be| {
            (if be { u64::from_be_bytes(b) } else { u64::from_le_bytes(b) }) as f64
        })?
        .into(),
    })
}

/// Fails if the stream holds more bytes: the header's sizes and the data disagree.
pub fn expect_end(path: &Path, r: &mut impl Read) -> Result<()> {
    let mut one = [0u8; 1];
    match r.read(&mut one) {
        Ok(0) => Ok(()),
        Ok(_) => Err(IoError::format(path, "data", "more voxel data than the header's sizes describe")),
        Err(e) => Err(IoError::format(path, "data", format!("cannot read voxel data: {e}"))),
    }
}

/// Applies `v·slope + intercept`, producing float32 (float64 for float64 sources).
pub fn rescale(data: VolumeData, slope: f64, inter: f64) -> VolumeData {
    #[allow(clippy::cast_possible_truncation)]
    fn f<T: raysplit::volume::Voxel>(v: &[T], s: f64, i: f64) -> VolumeData {
        v.iter().map(|x| (x.to_f64() * s + i) as f32).collect::<Vec<f32>>().into()
    }
    match &data {
        VolumeData::U8(b) => f(b.voxels(), slope, inter),
        VolumeData::U16(b) => f(b.voxels(), slope, inter),
        VolumeData::I16(b) => f(b.voxels(), slope, inter),
        VolumeData::F32(b) => f(b.voxels(), slope, inter),
        VolumeData::F64(b) => b.voxels().iter().map(|x| x * slope + inter).collect::<Vec<f64>>().into(),
    }
}
