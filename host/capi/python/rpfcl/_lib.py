"""ctypes mirror of rpf/rpf.h and the loading of librpf.

librpf is found, in order: $RPF_LIBRARY (a path to librpf.so*), the install tree relative to
this package (written by `cmake --install` into _install.py), then the system's loader
(librpf.so.<ABI>). ctypes.CDLL releases the GIL for the duration of every call.
"""
import ctypes
import os

ABI_VERSION = 1  # the rpf.h ABI these mirrors are written for

RPF_OK = 0
STATUS_NAMES = {
    0: "RPF_OK", 1: "RPF_ERR_INVALID_ARGUMENT", 2: "RPF_ERR_BAD_INPUT", 3: "RPF_ERR_NOT_FOUND",
    4: "RPF_ERR_BAD_MODEL", 5: "RPF_ERR_DEVICE", 6: "RPF_ERR_OUT_OF_MEMORY",
    7: "RPF_ERR_ABI_MISMATCH", 8: "RPF_ERR_ABORTED", 9: "RPF_ERR_INTERNAL",
}
TASK_ASSEMBLY, TASK_REGISTRATION = 0, 1
INTEGRATORS = {"euler": 0, "rk2": 1, "rk4": 2}

PROGRESS_FN = ctypes.CFUNCTYPE(ctypes.c_int32, ctypes.c_int64, ctypes.c_int64, ctypes.c_void_p)


class ContextParams(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_uint32), ("abi_version", ctypes.c_uint32),
                ("device", ctypes.c_int32)]


class AssembleParams(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_uint32), ("n_hypotheses", ctypes.c_int32),
                ("n_steps", ctypes.c_int32), ("integrator", ctypes.c_int32),
                ("num_points", ctypes.c_int32), ("deterministic", ctypes.c_int32),
                ("seed", ctypes.c_uint64), ("progress", PROGRESS_FN),
                ("user_data", ctypes.c_void_p), ("noise", ctypes.POINTER(ctypes.c_float)),
                ("refine", ctypes.c_int32)]


class DeviceInfo(ctypes.Structure):
    _fields_ = [("struct_size", ctypes.c_uint32), ("index", ctypes.c_int32),
                ("is_gpu", ctypes.c_int32), ("is_cpu", ctypes.c_int32),
                ("is_default", ctypes.c_int32), ("compute_units", ctypes.c_uint32),
                ("global_mem_bytes", ctypes.c_uint64), ("name", ctypes.c_char * 128),
                ("platform", ctypes.c_char * 128)]


class Part(ctypes.Structure):
    _fields_ = [("points", ctypes.POINTER(ctypes.c_float)),
                ("normals", ctypes.POINTER(ctypes.c_float)), ("n_points", ctypes.c_int64),
                ("faces", ctypes.POINTER(ctypes.c_int32)), ("n_faces", ctypes.c_int64)]


STRUCTS = {"rpf_context_params": ContextParams, "rpf_assemble_params": AssembleParams,
           "rpf_device_info": DeviceInfo, "rpf_part": Part}

_P = ctypes.c_void_p
_F = ctypes.POINTER(ctypes.c_float)
_D = ctypes.POINTER(ctypes.c_double)
_I64 = ctypes.POINTER(ctypes.c_int64)
_I32 = ctypes.POINTER(ctypes.c_int32)
_U8 = ctypes.POINTER(ctypes.c_uint8)
_S = ctypes.c_int32  # rpf_status

_SIGNATURES = {
    "rpf_status_name": (ctypes.c_char_p, [_S]),
    "rpf_abi_version": (ctypes.c_uint32, []),
    "rpf_version_string": (ctypes.c_char_p, []),
    "rpf_last_error": (ctypes.c_char_p, []),
    "rpf_device_count": (_S, [_I32]),
    "rpf_device_get_info": (_S, [ctypes.c_int32, ctypes.POINTER(DeviceInfo)]),
    "rpf_context_params_init_v": (None, [ctypes.POINTER(ContextParams), ctypes.c_uint32, ctypes.c_uint32]),
    "rpf_context_create": (_S, [ctypes.POINTER(ContextParams), ctypes.POINTER(_P)]),
    "rpf_context_free": (None, [_P]),
    "rpf_context_device_name": (ctypes.c_char_p, [_P]),
    "rpf_model_load": (_S, [_P, ctypes.c_char_p, ctypes.POINTER(_P)]),
    "rpf_default_model_path": (_S, [ctypes.c_int32, ctypes.c_char_p, ctypes.c_size_t]),
    "rpf_model_free": (None, [_P]),
    "rpf_model_num_points": (ctypes.c_int32, [_P]),
    "rpf_model_max_parts": (ctypes.c_int32, [_P]),
    "rpf_model_anchor_free": (ctypes.c_int32, [_P]),
    "rpf_model_task": (ctypes.c_char_p, [_P]),
    "rpf_assemble_params_init_v": (None, [ctypes.POINTER(AssembleParams), ctypes.c_uint32]),
    "rpf_assemble": (_S, [_P, _F, _F, _I64, ctypes.c_int32, ctypes.POINTER(AssembleParams), ctypes.POINTER(_P)]),
    "rpf_assemble_parts": (_S, [_P, ctypes.POINTER(Part), ctypes.c_int32, ctypes.POINTER(AssembleParams), ctypes.POINTER(_P)]),
    "rpf_register": (_S, [_P, _F, ctypes.c_int64, _F, ctypes.c_int64, ctypes.POINTER(AssembleParams), _F, ctypes.POINTER(_P)]),
    "rpf_register_parts": (_S, [_P, ctypes.POINTER(Part), ctypes.POINTER(Part), ctypes.POINTER(AssembleParams), _F, ctypes.POINTER(_P)]),
    "rpf_result_count": (ctypes.c_int32, [_P]),
    "rpf_result_n_parts": (ctypes.c_int32, [_P]),
    "rpf_result_num_points": (ctypes.c_int32, [_P]),
    "rpf_result_score": (ctypes.c_double, [_P, ctypes.c_int32]),
    "rpf_result_overlap": (ctypes.c_double, [_P, ctypes.c_int32]),
    "rpf_result_get_poses": (_S, [_P, ctypes.c_int32, _F]),
    "rpf_result_get_poses_f64": (_S, [_P, ctypes.c_int32, _D]),
    "rpf_result_warning_count": (ctypes.c_int32, [_P]),
    "rpf_result_warning": (ctypes.c_char_p, [_P, ctypes.c_int32]),
    "rpf_result_free": (None, [_P]),
    "rpf_encode": (_S, [_P, _F, _F, _I64, ctypes.c_int32, ctypes.POINTER(AssembleParams), ctypes.POINTER(_P)]),
    "rpf_latent_num_points": (ctypes.c_int64, [_P]),
    "rpf_latent_n_parts": (ctypes.c_int32, [_P]),
    "rpf_latent_get_points": (_S, [_P, _F, _I32, _U8]),
    "rpf_velocity": (_S, [_P, _P, _F, _F, ctypes.c_int32, _F]),
    "rpf_fit_poses": (_S, [_P, _F, _F, _D]),
    "rpf_latent_free": (None, [_P]),
}


def _candidates():
    env = os.environ.get("RPF_LIBRARY")
    if env:
        yield env
        return
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        from . import _install  # written by cmake --install
        yield os.path.normpath(os.path.join(here, _install.LIBRARY_DIR, _install.LIBRARY_NAME))
    except ImportError:
        pass
    yield "librpf.so.%d" % ABI_VERSION


def load():
    """The loaded librpf with every signature declared; raises OSError naming what was tried."""
    tried = []
    for c in _candidates():
        try:
            lib = ctypes.CDLL(c)
        except OSError as e:
            tried.append("%s (%s)" % (c, e))
            continue
        for name, (res, args) in _SIGNATURES.items():
            f = getattr(lib, name)
            f.restype = res
            f.argtypes = args
        return lib
    raise OSError("rpfcl: cannot load librpf; tried: " + "; ".join(tried) +
                  ". Set RPF_LIBRARY to the path of librpf.so.%d" % ABI_VERSION)
