// A pickle machine that never runs anything (protocols 0 to 5, every opcode of CPython's
// Lib/pickletools.py). It builds plain values (None, bools, ints, floats, strings, bytes,
// tuples, lists, dicts, sets) in an arena and turns every class or function reference
// (GLOBAL, STACK_GLOBAL, INST, OBJ) into an inert name. A call (REDUCE, NEWOBJ, NEWOBJ_EX,
// INST, OBJ) yields an inert object that remembers what it named, its arguments and the state
// BUILD gave it; nothing is imported, called or executed, ever.
//
// Only this allow-list is interpreted, because torch.save output needs it and each entry is
// pure data:
//   collections.OrderedDict          -> a dict (its items and BUILD state kept)
//   torch._utils._rebuild_tensor_v2, _rebuild_tensor_v3, _rebuild_parameter,
//   _rebuild_parameter_with_state     -> a Tensor value holding the call's arguments (the torch
//                                        layer, torch_file.hpp, interprets them)
//   torch.<X>Storage, torch.<dtype>   -> recognised names (values, never called)
//   _codecs.encode(str, "latin1")     -> bytes (how protocol 2 stores Python 3 bytes)
//   builtins.bytes(), set(list), frozenset(list) -> b"", a set (how protocols < 3 / < 4 store
//                                        them; __builtin__ in protocol 2 spelling)
// Every other name is "foreign": it is recorded (PickleDoc::foreign_globals) so that callers
// can report which globals a file refers to (os.system, builtins.eval, numpy..., Counter).
//
// Limits (PickleLimits) bound the objects, the memo, the stack and the marks, so a hostile
// stream fails cleanly instead of exhausting memory; every error names the opcode and the byte
// offset: "<source>: pickle: BINUNICODE (0x58) at byte 1234: string of 99999 bytes runs past
// the end of the stream".
#pragma once
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace rpf::io {

enum class PyKind : uint8_t {
    None,
    Bool,
    Int,
    BigInt,
    Float,
    Str,
    Bytes,
    Tuple,
    List,
    Dict,
    Set,
    FrozenSet,
    Global,        // a class or function name: module, name
    PersistentId,  // persistent_load(pid): items[0] is the pid
    Object,        // an inert call or instance: callee, args, state, items (APPEND), kv (SETITEM)
    Tensor,        // an allow-listed tensor rebuild call: name = function, args
};
const char* py_kind_name(PyKind k);

constexpr uint32_t kNoObject = 0xFFFFFFFFu;

struct PyObject {
    PyKind kind = PyKind::None;
    bool ordered = false;         // Dict built from collections.OrderedDict
    int64_t i = 0;                // Bool, Int
    double f = 0;                 // Float
    std::string s;                // Str, Bytes (raw bytes), BigInt (description), Global module
    std::string name;             // Global name; Object/Tensor: the callee's qualified name
    std::vector<uint32_t> items;  // Tuple/List/Set elements; Dict: k0, v0, k1, v1, ...;
                                  // Object: APPENDed items; PersistentId: {pid}
    std::vector<uint32_t> kv;     // Object: SETITEM pairs
    uint32_t callee = kNoObject;  // Object/Tensor: what was called (usually a Global)
    uint32_t args = kNoObject;    // Object/Tensor: the argument tuple
    uint32_t kwargs = kNoObject;  // Object: NEWOBJ_EX keyword arguments
    uint32_t state = kNoObject;   // Object/Dict/Tensor: BUILD state
    uint64_t offset = 0;          // byte offset of the opcode that made it
};

struct PickleLimits {
    uint64_t max_objects = 1u << 21;  // ~300 MB of arena at most
    uint64_t max_memo = 1u << 21;
    uint64_t max_stack = 1u << 21;
    uint64_t max_marks = 1u << 16;
    uint64_t max_line = 1u << 20;  // text opcodes (protocol 0)
};

class PickleDoc {
public:
    const PyObject& at(uint32_t id) const;
    size_t size() const { return objects_.size(); }
    uint32_t root() const { return root_; }
    int protocol() const { return protocol_; }    // highest PROTO seen (0 if none)
    uint64_t end_offset() const { return end_; }  // just after STOP
    const std::string& source() const { return source_; }

    // Qualified name -> number of references, for names outside the allow-list.
    const std::map<std::string, size_t>& foreign_globals() const { return foreign_; }

    // Dict lookup by string key (the last occurrence wins, as Python's overwrite would);
    // kNoObject when `dict` is not a Dict or lacks the key.
    uint32_t dict_get(uint32_t dict, const std::string& key) const;
    bool is_str(uint32_t id) const { return id < size() && at(id).kind == PyKind::Str; }
    bool is_int(uint32_t id) const { return id < size() && at(id).kind == PyKind::Int; }
    // A short description for messages: "int 3", "str 'abc'", "call to os.system", ...
    std::string describe(uint32_t id) const;
    std::string qualified(uint32_t global_id) const;  // "module.name" of a Global

private:
    friend class Unpickler;
    std::vector<PyObject> objects_;
    std::map<std::string, size_t> foreign_;
    uint32_t root_ = kNoObject;
    int protocol_ = 0;
    uint64_t end_ = 0;
    std::string source_;
};

// Runs the machine over data[0, n) until STOP (bytes after STOP are left alone: see
// PickleDoc::end_offset). `source` names the stream in errors. Throws rpf::Error.
PickleDoc unpickle(const uint8_t* data, size_t n, const std::string& source,
                   const PickleLimits& limits = {});

// Whether module.name is on the allow-list above (storage types and dtypes included).
bool pickle_global_allowed(const std::string& module, const std::string& name);

}  // namespace rpf::io
