"""Wrappers of kernels/activations.cl (C: host/src/ops/activations.c).

Each takes pyopencl arrays and returns the output array (``out=`` to reuse
one; in-place is allowed). Backward wrappers take the forward input x.
"""
from ._launch import elementwise


def relu_forward(x, out=None):
    return elementwise("activations", "relu_forward", (), (x,), ("x",), out, "y")


def relu_backward(x, dy, out=None):
    return elementwise("activations", "relu_backward", (), (x, dy), ("x", "dy"), out, "dx")


def leaky_relu_forward(x, slope=0.2, out=None):
    return elementwise("activations", "leaky_relu_forward", (slope,), (x,), ("x",), out, "y")


def leaky_relu_backward(x, dy, slope=0.2, out=None):
    return elementwise("activations", "leaky_relu_backward", (slope,), (x, dy), ("x", "dy"), out, "dx")


def sigmoid_forward(x, out=None):
    return elementwise("activations", "sigmoid_forward", (), (x,), ("x",), out, "y")


def sigmoid_backward(x, dy, out=None):
    return elementwise("activations", "sigmoid_backward", (), (x, dy), ("x", "dy"), out, "dx")


def _check_beta(beta):
    if not beta > 0:
        raise ValueError(f"softplus: beta must be > 0, got {beta}")


def softplus_forward(x, beta=1.0, threshold=20.0, out=None):
    _check_beta(beta)
    return elementwise("activations", "softplus_forward", (beta, threshold), (x,), ("x",), out, "y")


def softplus_backward(x, dy, beta=1.0, threshold=20.0, out=None):
    _check_beta(beta)
    return elementwise("activations", "softplus_backward", (beta, threshold), (x, dy), ("x", "dy"),
                       out, "dx")


def affine_forward(x, alpha, beta=0.0, out=None):
    """y = alpha·x + beta."""
    return elementwise("activations", "affine_forward", (alpha, beta), (x,), ("x",), out, "y")


def affine_backward(x, dy, alpha, beta=0.0, out=None):
    """dx = alpha·dy."""
    return elementwise("activations", "affine_backward", (alpha, beta), (x, dy), ("x", "dy"), out, "dx")
