"""rpfcl: Rectified Point Flow (rpf-cl) from Python, over librpf's C API with ctypes.

    import numpy as np, rpfcl
    m = rpfcl.Model()                      # the shipped assembly model, default OpenCL device
    res = m.assemble([part_a, part_b])     # each part an (n, 3) array in its own frame
    res.poses[0]                           # (P, 4, 4) best hypothesis: x' = T x, part -> assembled
    T = m.register(source, target)         # 4 x 4 T_target_source

No compiler is needed; one package serves every Python 3. The GIL is released during every
library call (ctypes.CDLL), so other Python threads run meanwhile. Failures raise rpfcl.Error
with the library's message; wrong shapes and dtypes are caught before the call.
"""
import ctypes
import weakref

import numpy as np

from . import _lib

__all__ = ["Error", "devices", "Model", "Result", "Latent", "version", "abi_version"]


class Error(RuntimeError):
    """A failure of librpf (status and message) or of the arguments given to rpfcl."""

    def __init__(self, message, status=None):
        super().__init__(message)
        self.status = status
        self.status_name = _lib.STATUS_NAMES.get(status, "RPF_ERR_UNKNOWN") if status is not None else None


_LIB = None


def _L():
    global _LIB
    if _LIB is None:
        lib = _lib.load()
        abi = lib.rpf_abi_version()
        if abi != _lib.ABI_VERSION:
            raise Error("rpfcl is written for librpf ABI %d, the loaded library is %s"
                        % (_lib.ABI_VERSION, lib.rpf_version_string().decode()), 7)
        _LIB = lib
    return _LIB


def _check(status):
    if status != _lib.RPF_OK:
        raise Error(_L().rpf_last_error().decode("utf-8", "replace"), status)


def version():
    return _L().rpf_version_string().decode()


def abi_version():
    return int(_L().rpf_abi_version())


def devices():
    """The OpenCL devices: a list of dicts (index, name, platform, type, global_mem_bytes,
    compute_units, default)."""
    lib = _L()
    n = ctypes.c_int32()
    _check(lib.rpf_device_count(ctypes.byref(n)))
    out = []
    for i in range(n.value):
        d = _lib.DeviceInfo()
        d.struct_size = ctypes.sizeof(d)
        _check(lib.rpf_device_get_info(i, ctypes.byref(d)))
        out.append({"index": d.index, "name": d.name.decode(), "platform": d.platform.decode(),
                    "type": "gpu" if d.is_gpu else "cpu" if d.is_cpu else "other",
                    "global_mem_bytes": int(d.global_mem_bytes),
                    "compute_units": int(d.compute_units), "default": bool(d.is_default)})
    return out


def _points(a, what, dtype=np.float32, allow_empty=False):
    """(n, 3) C-contiguous array of dtype, or Error naming `what`."""
    try:
        arr = np.asarray(a)
    except Exception as e:  # ragged lists and the like
        raise Error("%s: not an array (%s)" % (what, e))
    if arr.dtype == object or arr.dtype.kind not in "fiu":
        raise Error("%s: dtype %s is not a real number type (float32 expected)" % (what, arr.dtype))
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise Error("%s: shape %s, expected (n, 3)" % (what, arr.shape))
    if arr.shape[0] == 0 and not allow_empty:
        raise Error("%s: no points (shape %s)" % (what, arr.shape))
    return np.ascontiguousarray(arr, dtype=dtype)


def _fptr(a):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_float)) if a is not None else None


class Result:
    """Ranked hypotheses, best first: poses (K, P, 4, 4) float64, scores (K,) float64 (the
    point-weighted RMS of the per-part rigid fits in the input units; lower is better; assemblies
    are ranked by it), overlaps (K,) (registrations: the share of source points on the target,
    higher is better, the ranking; NaN for assemblies),
    warnings (list of str), num_points (the points the model saw)."""

    def __init__(self, handle):
        lib = _L()
        try:
            k, p = lib.rpf_result_count(handle), lib.rpf_result_n_parts(handle)
            self.poses = np.zeros((k, p, 4, 4), np.float64)
            for i in range(k):
                _check(lib.rpf_result_get_poses_f64(handle, i, self.poses[i].ctypes.data_as(ctypes.POINTER(ctypes.c_double))))
            self.scores = np.array([lib.rpf_result_score(handle, i) for i in range(k)], np.float64)
            self.overlaps = np.array([lib.rpf_result_overlap(handle, i) for i in range(k)], np.float64)
            self.warnings = [lib.rpf_result_warning(handle, i).decode()
                             for i in range(lib.rpf_result_warning_count(handle))]
            self.num_points = int(lib.rpf_result_num_points(handle))
        finally:
            lib.rpf_result_free(handle)

    def __repr__(self):
        return "rpfcl.Result(%d hypotheses, %d parts, best score %.6g)" % (
            self.poses.shape[0], self.poses.shape[1], self.scores[0] if len(self.scores) else float("nan"))


class Latent:
    """The parts after the pipeline and the encoder (Model.encode): for your own sampler.
    condition (N, 3) model-frame points, part (N,) part index, anchor (N,) bool."""

    def __init__(self, model, handle):
        self._model = model
        self._h = handle
        self._fin = weakref.finalize(self, _L().rpf_latent_free, handle)
        lib = _L()
        n = int(lib.rpf_latent_num_points(handle))
        self.num_points, self.n_parts = n, int(lib.rpf_latent_n_parts(handle))
        self.condition = np.zeros((n, 3), np.float32)
        self.part = np.zeros(n, np.int32)
        anchor = np.zeros(n, np.uint8)
        _check(lib.rpf_latent_get_points(handle, _fptr(self.condition),
                                         self.part.ctypes.data_as(ctypes.POINTER(ctypes.c_int32)),
                                         anchor.ctypes.data_as(ctypes.POINTER(ctypes.c_uint8))))
        self.anchor = anchor.astype(bool)

    def velocity(self, x_t, t):
        """One batched flow-model call: x_t (B, N, 3) or (N, 3), t (B,) or a scalar, official
        convention (t = 1 noise, t = 0 data); returns v of x_t's shape (x <- x - dt v)."""
        x = np.asarray(x_t)
        single = x.ndim == 2
        if single:
            x = x[None]
        if x.ndim != 3 or x.shape[1:] != (self.num_points, 3):
            raise Error("x_t: shape %s, expected (B, %d, 3)" % (np.shape(x_t), self.num_points))
        if x.dtype.kind not in "fiu":
            raise Error("x_t: dtype %s is not a real number type" % x.dtype)
        x = np.ascontiguousarray(x, np.float32)
        tt = np.ascontiguousarray(np.broadcast_to(np.asarray(t, np.float32), (x.shape[0],)))
        v = np.zeros_like(x)
        _check(_L().rpf_velocity(self._model._h, self._h, _fptr(x), _fptr(tt), x.shape[0], _fptr(v)))
        return v[0] if single else v

    def fit_poses(self, x0):
        """Predicted points (N, 3), model frame -> (poses (P, 4, 4) float32, score)."""
        x = _points(x0, "x0")
        if x.shape[0] != self.num_points:
            raise Error("x0: %d points, the latent has %d" % (x.shape[0], self.num_points))
        poses = np.zeros((self.n_parts, 4, 4), np.float32)
        score = ctypes.c_double()
        _check(_L().rpf_fit_poses(self._h, _fptr(x), _fptr(poses), ctypes.byref(score)))
        return poses, score.value


class Model:
    """A model on one OpenCL device. path None: the shipped assembly model; device None: as
    the CLI picks (RPF_DEVICE, else the first GPU, else the first CPU)."""

    def __init__(self, path=None, device=None):
        lib = _L()
        if device is not None and (not isinstance(device, (int, np.integer)) or device < 0):
            raise Error("device: %r is not a device index (see rpfcl.devices())" % (device,))
        if path is not None and not isinstance(path, (str, bytes)) and not hasattr(path, "__fspath__"):
            raise Error("path: %r is not a file path" % (path,))
        p = _lib.ContextParams()
        lib.rpf_context_params_init_v(ctypes.byref(p), ctypes.sizeof(p), _lib.ABI_VERSION)
        p.device = -1 if device is None else int(device)
        ctx = ctypes.c_void_p()
        _check(lib.rpf_context_create(ctypes.byref(p), ctypes.byref(ctx)))
        self._ctx = ctx.value
        self._ctx_fin = weakref.finalize(self, lib.rpf_context_free, self._ctx)
        m = ctypes.c_void_p()
        import os
        bpath = None if path is None else os.fsencode(path)
        _check(lib.rpf_model_load(self._ctx, bpath, ctypes.byref(m)))
        self._h = m.value
        # the model is freed before its context (the library keeps the context alive anyway)
        self._fin = weakref.finalize(self, lib.rpf_model_free, self._h)
        self.device_name = lib.rpf_context_device_name(self._ctx).decode()
        self.num_points = int(lib.rpf_model_num_points(self._h))
        self.max_parts = int(lib.rpf_model_max_parts(self._h))
        self.anchor_free = bool(lib.rpf_model_anchor_free(self._h))
        self.task = lib.rpf_model_task(self._h).decode()

    def _params(self, hypotheses, steps, seed, integrator, num_points, deterministic, progress, noise,
                refine=False):
        lib = _L()
        p = _lib.AssembleParams()
        lib.rpf_assemble_params_init_v(ctypes.byref(p), ctypes.sizeof(p))
        for name, v in (("hypotheses", hypotheses), ("num_points", num_points)):
            if not isinstance(v, (int, np.integer)):
                raise Error("%s: %r is not an integer" % (name, v))
        if steps is not None and not isinstance(steps, (int, np.integer)):
            raise Error("steps: %r is not an integer" % (steps,))
        if integrator not in _lib.INTEGRATORS:
            raise Error("integrator: %r is not one of %s" % (integrator, sorted(_lib.INTEGRATORS)))
        p.n_hypotheses = int(hypotheses)
        if steps is not None:
            p.n_steps = int(steps)
        p.integrator = _lib.INTEGRATORS[integrator]
        p.num_points = int(num_points)
        p.deterministic = 1 if deterministic else 0
        p.refine = 1 if refine else 0
        p.seed = int(seed) & 0xFFFFFFFFFFFFFFFF
        keep = []
        if progress is not None:
            def cb(done, total, _user):
                try:
                    return 1 if progress(done, total) is False else 0
                except Exception:
                    return 1  # an exception in the callback stops the call
            fn = _lib.PROGRESS_FN(cb)
            p.progress = fn
            keep.append(fn)
        if noise is not None:
            n = num_points if num_points > 0 else self.num_points
            arr = np.asarray(noise)
            if arr.shape != (int(hypotheses), n, 3):
                raise Error("noise: shape %s, expected (%d, %d, 3)" % (arr.shape, hypotheses, n))
            arr = np.ascontiguousarray(arr, np.float32)
            keep.append(arr)
            p.noise = _fptr(arr)
        return p, keep

    def _parts(self, parts, normals, faces):
        if isinstance(parts, np.ndarray) or not hasattr(parts, "__len__"):
            raise Error("parts: a list of (n, 3) arrays expected, got %s" % type(parts).__name__)
        if len(parts) < 2:
            raise Error("parts: at least 2 parts are needed, got %d" % len(parts))
        if len(parts) > self.max_parts:
            raise Error("parts: %d parts are more than the model takes (%d)" % (len(parts), self.max_parts))
        pts = [_points(a, "parts[%d]" % i) for i, a in enumerate(parts)]
        nrm = [None] * len(pts)
        if normals is not None:
            if len(normals) != len(pts):
                raise Error("normals: %d arrays for %d parts" % (len(normals), len(pts)))
            nrm = [None if n is None else _points(n, "normals[%d]" % i) for i, n in enumerate(normals)]
            for i, (a, n) in enumerate(zip(pts, nrm)):
                if n is not None and n.shape != a.shape:
                    raise Error("normals[%d]: shape %s, parts[%d] is %s" % (i, n.shape, i, a.shape))
        fcs = [None] * len(pts)
        if faces is not None:
            if len(faces) != len(pts):
                raise Error("faces: %d arrays for %d parts" % (len(faces), len(pts)))
            for i, f in enumerate(faces):
                if f is None:
                    continue
                fa = np.asarray(f)
                if fa.dtype.kind not in "iu" or fa.ndim != 2 or fa.shape[1] != 3:
                    raise Error("faces[%d]: shape %s dtype %s, expected (m, 3) integers" % (i, fa.shape, fa.dtype))
                fcs[i] = np.ascontiguousarray(fa, np.int32)
        arr = (_lib.Part * len(pts))()
        for i in range(len(pts)):
            arr[i].points = _fptr(pts[i])
            arr[i].normals = _fptr(nrm[i])
            arr[i].n_points = pts[i].shape[0]
            if fcs[i] is not None:
                arr[i].faces = fcs[i].ctypes.data_as(ctypes.POINTER(ctypes.c_int32))
                arr[i].n_faces = fcs[i].shape[0]
        return arr, (pts, nrm, fcs)

    def assemble(self, parts, normals=None, hypotheses=1, steps=None, seed=0, integrator="euler",
                 num_points=0, deterministic=False, faces=None, progress=None, noise=None):
        """Poses of the parts (a list of (n_i, 3) arrays, each in its own frame) in one common
        assembled frame. normals / faces: optional lists like parts (faces (m, 3) vertex indices:
        meshes, sampled by area). progress(done, total) may return False to stop. Returns a
        Result; res.poses[k, i] maps part i: x' = T x."""
        arr, keep = self._parts(parts, normals, faces)
        p, keep2 = self._params(hypotheses, steps, seed, integrator, num_points, deterministic, progress, noise)
        r = ctypes.c_void_p()
        _check(_L().rpf_assemble_parts(self._h, arr, len(arr), ctypes.byref(p), ctypes.byref(r)))
        return Result(r.value)

    def register(self, source, target, seed=0, hypotheses=1, steps=None, integrator="euler",
                 num_points=0, deterministic=False, refine=False, full=False):
        """Pairwise registration: the 4 x 4 T_target_source (float64) that maps the source points
        into the target's frame; the target is the anchor. full=True: (T, Result), the Result's
        poses being [T_target_source, identity] per hypothesis, ranked by overlap. refine: ICP
        of every hypothesis on the full point sets."""
        s = _points(source, "source")
        t = _points(target, "target")
        p, keep = self._params(hypotheses, steps, seed, integrator, num_points, deterministic, None, None,
                               refine)
        T = np.zeros((4, 4), np.float32)
        r = ctypes.c_void_p()
        _check(_L().rpf_register(self._h, _fptr(s), s.shape[0], _fptr(t), t.shape[0], ctypes.byref(p),
                                 _fptr(T), ctypes.byref(r)))
        res = Result(r.value)
        return (res.poses[0, 0], res) if full else res.poses[0, 0]

    def encode(self, parts, normals=None, seed=0, num_points=0, deterministic=False):
        """The parts through the pipeline and the encoder once: a Latent for your own sampler."""
        pts = [_points(a, "parts[%d]" % i) for i, a in enumerate(parts)] if not isinstance(parts, np.ndarray) else None
        if pts is None or len(pts) < 2:
            raise Error("parts: a list of at least 2 (n, 3) arrays expected")
        cat = np.ascontiguousarray(np.concatenate(pts), np.float32)
        sizes = np.array([a.shape[0] for a in pts], np.int64)
        ncat = None
        if normals is not None:
            ncat = np.ascontiguousarray(np.concatenate([_points(n, "normals[%d]" % i) for i, n in enumerate(normals)]), np.float32)
            if ncat.shape != cat.shape:
                raise Error("normals: shape %s, the parts have %s" % (ncat.shape, cat.shape))
        p, keep = self._params(1, None, seed, "euler", num_points, deterministic, None, None)
        h = ctypes.c_void_p()
        _check(_L().rpf_encode(self._h, _fptr(cat), _fptr(ncat), sizes.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
                               len(pts), ctypes.byref(p), ctypes.byref(h)))
        return Latent(self, h.value)
