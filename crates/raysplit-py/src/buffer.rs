//! Lending numpy memory to the core without a copy.
#![allow(unsafe_code)]

use numpy::{Element, PyArray3, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use raysplit::VoxelBuffer;

/// A C-contiguous numpy array seen as a voxel slice. Holding `owner` keeps the array (and
/// so its memory) alive; numpy refuses to resize an array that is referenced, so the
/// pointer stays valid for the buffer's life.
pub struct NumpyBuffer<T> {
    _owner: Py<PyAny>,
    ptr: *const T,
    len: usize,
}

// SAFETY: the buffer only reads the memory, which `_owner` keeps alive and in place; the
// Python object itself is never touched without the GIL (dropping a `Py` without it defers
// the decref to PyO3's pool).
unsafe impl<T: Sync> Send for NumpyBuffer<T> {}
unsafe impl<T: Sync> Sync for NumpyBuffer<T> {}

impl<T: Element> NumpyBuffer<T> {
    /// Borrows `arr`, which must be C-contiguous.
    pub fn new(arr: &Bound<'_, PyArray3<T>>) -> PyResult<Self> {
        if !arr.is_c_contiguous() {
            return Err(PyValueError::new_err("internal: volume array is not C-contiguous"));
        }
        let len = arr.len();
        let ptr = arr.data().cast_const();
        Ok(NumpyBuffer { _owner: arr.clone().into_any().unbind(), ptr, len })
    }
}

impl<T: Send + Sync> VoxelBuffer<T> for NumpyBuffer<T> {
    fn voxels(&self) -> &[T] {
        if self.len == 0 {
            return &[];
        }
        // SAFETY: `ptr` points to `len` initialised, aligned elements of a C-contiguous
        // array that `_owner` keeps alive (see the type's comment).
        unsafe { std::slice::from_raw_parts(self.ptr, self.len) }
    }
}
