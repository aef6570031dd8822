//! NumPy arrays read and refilled through their fields, where they are exactly what the fast
//! paths take.

use pyo3::prelude::*;
use pyo3::types::PyTuple;

/// `numpy.ndarray` and NumPy's float32 dtype: what the fast paths of observations and actions
/// compare an object's type and dtype with.
pub(crate) struct NumpyTypes {
    ndarray: Py<pyo3::types::PyType>,
    float32: Py<numpy::PyArrayDescr>,
}

impl NumpyTypes {
    pub(crate) fn new(py: Python<'_>) -> Self {
        // SAFETY: NumPy's array type object, which lives as long as NumPy (never unloaded).
        let ndarray = unsafe {
            pyo3::types::PyType::from_borrowed_type_ptr(
                py,
                numpy::npyffi::get_type_object(py, numpy::npyffi::NpyTypes::PyArray_Type),
            )
        };
        Self {
            ndarray: ndarray.unbind(),
            float32: numpy::dtype::<f32>(py).unbind(),
        }
    }

    /// The fields of `obj` where it is a `numpy.ndarray` (not a subclass) of NumPy's own
    /// float32 dtype.
    pub(crate) fn float32_array<'a>(
        &self,
        obj: &'a Bound<'_, PyAny>,
    ) -> Option<&'a numpy::npyffi::PyArrayObject_fields> {
        // SAFETY: an exact ndarray is a `PyArrayObject`; the reference lives no longer than
        // `obj`'s borrow, with the GIL held.
        unsafe {
            if pyo3::ffi::Py_TYPE(obj.as_ptr()) != self.ndarray.as_ptr().cast() {
                return None;
            }
            let a = &*numpy::npyffi::_PyArray_GET_ITEM_DATA(obj.as_ptr().cast());
            (a.descr.cast() == self.float32.as_ptr()).then_some(a)
        }
    }
}

/// Where `args` is a `(array,)` that nothing else refers to, and its array still the
/// `numpy.ndarray` of `len` float32 values that [`GymEnv::step_args`] made (one-dimensional,
/// C-contiguous, writable, aligned, owning its data) and that nothing else refers to (no
/// reference, so no view either, and no weak reference): its data, to be refilled.
pub(crate) fn reusable(
    args: &Bound<'_, PyTuple>,
    len: usize,
    numpy: &NumpyTypes,
) -> Option<*mut f32> {
    use numpy::npyffi::{
        NPY_ARRAY_ALIGNED, NPY_ARRAY_C_CONTIGUOUS, NPY_ARRAY_OWNDATA, NPY_ARRAY_WRITEABLE, npy_intp,
    };
    let made = NPY_ARRAY_C_CONTIGUOUS | NPY_ARRAY_WRITEABLE | NPY_ARRAY_ALIGNED | NPY_ARRAY_OWNDATA;
    // SAFETY: reference counts of live objects, read with the GIL held.
    if unsafe { pyo3::ffi::Py_REFCNT(args.as_ptr()) } != 1 {
        return None;
    }
    let array = args.get_borrowed_item(0).ok()?;
    if unsafe { pyo3::ffi::Py_REFCNT(array.as_ptr()) } != 1 {
        return None;
    }
    let a = numpy.float32_array(&array)?;
    // SAFETY: a one-dimensional array has one dimension and one stride.
    let ok = a.flags & made == made
        && a.base.is_null()
        && a.weakreflist.is_null()
        && a.nd == 1
        && unsafe {
            *a.dimensions == len as npy_intp && *a.strides == size_of::<f32>() as npy_intp
        };
    ok.then_some(a.data.cast())
}
