"""pygraf_cl — the libgraf_cl kernels from Python, over pyopencl.

The same kernel sources as the C library, built with the same option string
(``BuildOptions.to_string`` mirrors ``graf_build_options_string``). Every
kernel has a wrapper here named like its C host wrapper without the
``graf_`` prefix::

    import pyopencl as cl, pyopencl.array as cla, numpy as np
    import pygraf_cl as pg

    queue = pg.default_queue()               # honours GRAF_CL_DEVICE
    x = cla.to_device(queue, np.linspace(-2, 2, 9, dtype=np.float32))
    y = pg.activations.relu_forward(x)       # a new array, or pass out=
    print(y.get())

Wrappers take and return ``pyopencl.array.Array`` (offsets honoured: a view
``a[3:]`` works) and enqueue without waiting; ``.get()`` waits.
"""
from . import options, program
from .options import FEATURES, BuildOptions
from .program import default_queue, kernel_dir

# One line per kernel family (pygraf_cl/<family>.py).
from . import activations  # noqa: E402
from . import reduce  # noqa: E402
from . import loss  # noqa: E402
from . import optim  # noqa: E402
from . import encoding  # noqa: E402
from . import sampling  # noqa: E402
from . import compositing  # noqa: E402
from . import mlp  # noqa: E402
from . import schedule  # noqa: E402
from . import rng  # noqa: E402
from . import poses  # noqa: E402
from . import rays  # noqa: E402
from . import patch  # noqa: E402
from . import conv  # noqa: E402
from . import norm  # noqa: E402
from . import spectral_norm  # noqa: E402
from . import scene  # noqa: E402
from . import elementwise  # noqa: E402
from . import discriminator  # noqa: E402
from . import augment  # noqa: E402

__all__ = ["options", "program", "BuildOptions", "FEATURES", "default_queue", "kernel_dir"]
__version__ = "0.1.0"
