#pragma once
// Fresh NumPy arrays owned by their buffer, shared by the kernels that return arrays.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <cstddef>
#include <initializer_list>

namespace retarget_core {

template <typename T>
using NumpyArray = nanobind::ndarray<nanobind::numpy, T>;

// A fresh C-ordered NumPy array that owns its buffer; `data` receives the pointer to fill.
template <typename T>
NumpyArray<T> new_array(std::initializer_list<size_t> shape, T*& data) {
    size_t n = 1;
    for (size_t s : shape) n *= s;
    data = new T[n > 0 ? n : 1];
    nanobind::capsule owner(data, [](void* p) noexcept { delete[] static_cast<T*>(p); });
    return NumpyArray<T>(data, shape.size(), shape.begin(), owner);
}

}  // namespace retarget_core
