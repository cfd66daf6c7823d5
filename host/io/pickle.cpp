// The inert pickle machine (see pickle.hpp). Opcode semantics follow CPython's Modules/_pickle.c
// and Lib/pickletools.py; where CPython would call something we record an inert object.
#include "host/io/pickle.hpp"

#include <algorithm>
#include <charconv>
#include <cstring>
#include <unordered_map>

#include "host/error.hpp"

namespace rpf::io {

const char* py_kind_name(PyKind k) {
    switch (k) {
        case PyKind::None: return "None";
        case PyKind::Bool: return "bool";
        case PyKind::Int: return "int";
        case PyKind::BigInt: return "int";
        case PyKind::Float: return "float";
        case PyKind::Str: return "str";
        case PyKind::Bytes: return "bytes";
        case PyKind::Tuple: return "tuple";
        case PyKind::List: return "list";
        case PyKind::Dict: return "dict";
        case PyKind::Set: return "set";
        case PyKind::FrozenSet: return "frozenset";
        case PyKind::Global: return "global";
        case PyKind::PersistentId: return "persistent id";
        case PyKind::Object: return "object";
        case PyKind::Tensor: return "tensor";
    }
    return "?";
}

namespace {

bool is_storage_type(const std::string& name) {
    static const char* const kNames[] = {
        "FloatStorage",    "DoubleStorage",  "HalfStorage",          "BFloat16Storage",
        "LongStorage",     "IntStorage",     "ShortStorage",         "CharStorage",
        "ByteStorage",     "BoolStorage",    "ComplexFloatStorage",  "ComplexDoubleStorage",
        "QInt8Storage",    "QUInt8Storage",  "QInt32Storage",        "QUInt4x2Storage",
        "QUInt2x4Storage", "UntypedStorage", "Float8_e4m3fnStorage", "Float8_e5m2Storage"};
    for (const char* n : kNames)
        if (name == n) return true;
    return false;
}

bool is_dtype(const std::string& name) {
    static const char* const kNames[] = {
        "float32",  "float",  "float64", "double",        "float16",    "half",
        "bfloat16", "int64",  "long",    "int32",         "int",        "int16",
        "short",    "int8",   "uint8",   "bool",          "complex64",  "complex128",
        "uint16",   "uint32", "uint64",  "float8_e4m3fn", "float8_e5m2"};
    for (const char* n : kNames)
        if (name == n) return true;
    return false;
}

bool is_tensor_rebuild(const std::string& module, const std::string& name) {
    return module == "torch._utils" &&
           (name == "_rebuild_tensor_v2" || name == "_rebuild_tensor_v3" ||
            name == "_rebuild_parameter" || name == "_rebuild_parameter_with_state");
}

// Opcode names (pickletools) for messages.
const char* opname(uint8_t op) {
    switch (op) {
        case '(': return "MARK";
        case '.': return "STOP";
        case '0': return "POP";
        case '1': return "POP_MARK";
        case '2': return "DUP";
        case 'F': return "FLOAT";
        case 'I': return "INT";
        case 'J': return "BININT";
        case 'K': return "BININT1";
        case 'L': return "LONG";
        case 'M': return "BININT2";
        case 'N': return "NONE";
        case 'P': return "PERSID";
        case 'Q': return "BINPERSID";
        case 'R': return "REDUCE";
        case 'S': return "STRING";
        case 'T': return "BINSTRING";
        case 'U': return "SHORT_BINSTRING";
        case 'V': return "UNICODE";
        case 'X': return "BINUNICODE";
        case 'a': return "APPEND";
        case 'b': return "BUILD";
        case 'c': return "GLOBAL";
        case 'd': return "DICT";
        case '}': return "EMPTY_DICT";
        case 'e': return "APPENDS";
        case 'g': return "GET";
        case 'h': return "BINGET";
        case 'i': return "INST";
        case 'j': return "LONG_BINGET";
        case 'l': return "LIST";
        case ']': return "EMPTY_LIST";
        case 'o': return "OBJ";
        case 'p': return "PUT";
        case 'q': return "BINPUT";
        case 'r': return "LONG_BINPUT";
        case 's': return "SETITEM";
        case 't': return "TUPLE";
        case ')': return "EMPTY_TUPLE";
        case 'u': return "SETITEMS";
        case 'G': return "BINFLOAT";
        case 'B': return "BINBYTES";
        case 'C': return "SHORT_BINBYTES";
        case 0x80: return "PROTO";
        case 0x81: return "NEWOBJ";
        case 0x82: return "EXT1";
        case 0x83: return "EXT2";
        case 0x84: return "EXT4";
        case 0x85: return "TUPLE1";
        case 0x86: return "TUPLE2";
        case 0x87: return "TUPLE3";
        case 0x88: return "NEWTRUE";
        case 0x89: return "NEWFALSE";
        case 0x8a: return "LONG1";
        case 0x8b: return "LONG4";
        case 0x8c: return "SHORT_BINUNICODE";
        case 0x8d: return "BINUNICODE8";
        case 0x8e: return "BINBYTES8";
        case 0x8f: return "EMPTY_SET";
        case 0x90: return "ADDITEMS";
        case 0x91: return "FROZENSET";
        case 0x92: return "NEWOBJ_EX";
        case 0x93: return "STACK_GLOBAL";
        case 0x94: return "MEMOIZE";
        case 0x95: return "FRAME";
        case 0x96: return "BYTEARRAY8";
        case 0x97: return "NEXT_BUFFER";
        case 0x98: return "READONLY_BUFFER";
        default: return nullptr;
    }
}

void append_utf8(std::string& out, uint32_t cp) {
    if (cp < 0x80) {
        out.push_back(static_cast<char>(cp));
    } else if (cp < 0x800) {
        out.push_back(static_cast<char>(0xC0 | (cp >> 6)));
        out.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
    } else if (cp < 0x10000) {
        out.push_back(static_cast<char>(0xE0 | (cp >> 12)));
        out.push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3F)));
        out.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
    } else {
        out.push_back(static_cast<char>(0xF0 | (cp >> 18)));
        out.push_back(static_cast<char>(0x80 | ((cp >> 12) & 0x3F)));
        out.push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3F)));
        out.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
    }
}

int hexval(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

// UTF-8 string -> latin-1 bytes (every code point must be < 256); false otherwise.
bool utf8_to_latin1(const std::string& in, std::string& out) {
    out.clear();
    for (size_t i = 0; i < in.size();) {
        const auto c = static_cast<unsigned char>(in[i]);
        if (c < 0x80) {
            out.push_back(static_cast<char>(c));
            ++i;
        } else if ((c & 0xE0) == 0xC0 && i + 1 < in.size() &&
                   (static_cast<unsigned char>(in[i + 1]) & 0xC0) == 0x80) {
            const uint32_t cp =
                ((c & 0x1Fu) << 6) | (static_cast<unsigned char>(in[i + 1]) & 0x3Fu);
            if (cp > 0xFF) return false;
            out.push_back(static_cast<char>(cp));
            i += 2;
        } else {
            return false;
        }
    }
    return true;
}

}  // namespace

bool pickle_global_allowed(const std::string& module, const std::string& name) {
    if (module == "collections" && name == "OrderedDict") return true;
    if (module == "_codecs" && name == "encode") return true;
    if ((module == "builtins" || module == "__builtin__") &&
        (name == "bytes" || name == "set" || name == "frozenset"))
        return true;
    if (is_tensor_rebuild(module, name)) return true;
    if (module == "torch" && (is_storage_type(name) || is_dtype(name))) return true;
    return false;
}

const PyObject& PickleDoc::at(uint32_t id) const {
    RPF_CHECK(id < objects_.size(), source_, ": pickle: object ", id, " does not exist");
    return objects_[id];
}

uint32_t PickleDoc::dict_get(uint32_t dict, const std::string& key) const {
    if (dict >= size() || at(dict).kind != PyKind::Dict) return kNoObject;
    const auto& it = at(dict).items;
    for (size_t k = it.size(); k >= 2; k -= 2)
        if (is_str(it[k - 2]) && at(it[k - 2]).s == key) return it[k - 1];
    return kNoObject;
}

std::string PickleDoc::qualified(uint32_t id) const {
    if (id >= size()) return "?";
    const PyObject& o = at(id);
    if (o.kind == PyKind::Global) return o.s + "." + o.name;
    return std::string("<") + py_kind_name(o.kind) + ">";
}

std::string PickleDoc::describe(uint32_t id) const {
    if (id >= size()) return "nothing";
    const PyObject& o = at(id);
    switch (o.kind) {
        case PyKind::None: return "None";
        case PyKind::Bool: return o.i ? "True" : "False";
        case PyKind::Int: return "int " + std::to_string(o.i);
        case PyKind::BigInt: return "int " + o.s;
        case PyKind::Float: return "float " + std::to_string(o.f);
        case PyKind::Str: {
            std::string s = o.s.size() > 40 ? o.s.substr(0, 40) + "..." : o.s;
            return "str '" + s + "'";
        }
        case PyKind::Bytes: return "bytes of length " + std::to_string(o.s.size());
        case PyKind::Tuple:
        case PyKind::List:
        case PyKind::Set:
        case PyKind::FrozenSet:
            return std::string(py_kind_name(o.kind)) + " of " + std::to_string(o.items.size()) +
                   " items";
        case PyKind::Dict: return "dict of " + std::to_string(o.items.size() / 2) + " items";
        case PyKind::Global: return "global " + o.s + "." + o.name;
        case PyKind::PersistentId: return "persistent id";
        case PyKind::Object: return "object made by " + o.name + " (not run)";
        case PyKind::Tensor: return "tensor";
    }
    return "?";
}

// ------------------------------------------------------------------------------- the machine
class Unpickler {
public:
    Unpickler(const uint8_t* d, size_t n, const std::string& src, const PickleLimits& lim)
        : d_(d), n_(n), lim_(lim) {
        doc_.source_ = src;
        // Most opcodes make at most one object and take 2 bytes or more with their argument.
        doc_.objects_.reserve(static_cast<size_t>(std::min<uint64_t>(n / 2 + 16, lim.max_objects)));
    }

    PickleDoc run() {
        while (true) {
            RPF_CHECK(pos_ < n_, doc_.source_, ": pickle: stream ends at byte ", n_,
                      " without STOP (truncated)");
            op_at_ = pos_;
            op_ = d_[pos_++];
            if (!step()) break;
        }
        doc_.end_ = pos_;
        return std::move(doc_);
    }

private:
    // ---- errors and raw reads
    template <typename... A>
    [[noreturn]] void fail(const A&... a) const {
        const char* nm = opname(op_);
        char hex[8];
        std::snprintf(hex, sizeof(hex), "0x%02x", op_);
        throw Error(detail::concat_message(doc_.source_, ": pickle: ", nm ? nm : "opcode", " (",
                                           hex, ") at byte ", op_at_, ": ", a...));
    }
    const uint8_t* take(uint64_t k) {
        if (k > n_ - pos_)
            fail(k, " bytes of argument run past the end of the stream (", n_ - pos_,
                 " left; truncated)");
        const uint8_t* p = d_ + pos_;
        pos_ += k;
        return p;
    }
    uint64_t le(int bytes) {
        const uint8_t* p = take(bytes);
        uint64_t v = 0;
        for (int b = bytes - 1; b >= 0; --b) v = (v << 8) | p[b];
        return v;
    }
    std::string line() {
        const size_t lim = static_cast<size_t>(std::min<uint64_t>(n_ - pos_, lim_.max_line + 1));
        const void* nl = std::memchr(d_ + pos_, '\n', lim);
        if (!nl) fail("no end of line within ", lim, " bytes (truncated or not protocol 0 text)");
        const size_t len = static_cast<const uint8_t*>(nl) - (d_ + pos_);
        std::string s(reinterpret_cast<const char*>(d_ + pos_), len);
        pos_ += len + 1;
        if (!s.empty() && s.back() == '\r') s.pop_back();
        return s;
    }

    // ---- arena and stack
    uint32_t make(PyKind k) {
        if (doc_.objects_.size() >= lim_.max_objects)
            fail("more than ", lim_.max_objects, " objects (limit)");
        PyObject o;
        o.kind = k;
        o.offset = op_at_;
        doc_.objects_.push_back(std::move(o));
        return static_cast<uint32_t>(doc_.objects_.size() - 1);
    }
    PyObject& obj(uint32_t id) { return doc_.objects_[id]; }
    void push(uint32_t id) {
        if (stack_.size() >= lim_.max_stack) fail("stack deeper than ", lim_.max_stack, " (limit)");
        stack_.push_back(id);
    }
    size_t fence() const { return marks_.empty() ? 0 : marks_.back(); }
    uint32_t pop() {
        if (stack_.size() <= fence()) fail("stack underflow (nothing above the mark)");
        uint32_t v = stack_.back();
        stack_.pop_back();
        return v;
    }
    uint32_t& top() {
        if (stack_.size() <= fence()) fail("stack underflow (nothing above the mark)");
        return stack_.back();
    }
    std::vector<uint32_t> pop_mark() {
        if (marks_.empty()) fail("no MARK to pop to");
        const size_t m = marks_.back();
        marks_.pop_back();
        std::vector<uint32_t> items(stack_.begin() + static_cast<std::ptrdiff_t>(m), stack_.end());
        stack_.resize(m);
        return items;
    }
    uint32_t make_int(int64_t v) {
        uint32_t id = make(PyKind::Int);
        obj(id).i = v;
        return id;
    }
    uint32_t make_str(PyKind k, std::string s) {
        uint32_t id = make(k);
        obj(id).s = std::move(s);
        return id;
    }
    uint32_t make_seq(PyKind k, std::vector<uint32_t> items) {
        uint32_t id = make(k);
        obj(id).items = std::move(items);
        return id;
    }
    void memo_put(uint64_t key) {
        if (stack_.size() <= fence()) fail("memo PUT with an empty stack");
        if (memo_.size() >= lim_.max_memo && !memo_.count(key))
            fail("memo larger than ", lim_.max_memo, " entries (limit)");
        memo_[key] = stack_.back();
    }
    uint64_t memo_key_line() {  // GET / PUT: a decimal key on its own line
        const std::string l = line();
        uint64_t k = 0;
        auto r = std::from_chars(l.data(), l.data() + l.size(), k);
        if (r.ec != std::errc() || r.ptr != l.data() + l.size()) fail("bad memo key '", l, "'");
        return k;
    }
    void memo_get(uint64_t key) {
        auto it = memo_.find(key);
        if (it == memo_.end()) fail("memo key ", key, " was never PUT");
        push(it->second);
    }

    // ---- ints
    uint32_t int_from_le_bytes(const uint8_t* p, uint64_t k) {
        if (k == 0) return make_int(0);
        if (k <= 8) {
            uint64_t v = 0;
            for (uint64_t b = k; b-- > 0;) v = (v << 8) | p[b];
            if (k < 8 && (p[k - 1] & 0x80)) v |= ~uint64_t(0) << (8 * k);  // sign-extend
            return make_int(static_cast<int64_t>(v));
        }
        const bool neg = p[k - 1] & 0x80;
        return make_str(PyKind::BigInt, std::string(neg ? "-" : "") + "<" + std::to_string(8 * k) +
                                            "-bit integer>");
    }
    uint32_t int_from_text(std::string s, bool bool_form) {
        if (!s.empty() && s.back() == 'L') s.pop_back();
        if (bool_form && s == "00") {
            uint32_t id = make(PyKind::Bool);
            obj(id).i = 0;
            return id;
        }
        if (bool_form && s == "01") {
            uint32_t id = make(PyKind::Bool);
            obj(id).i = 1;
            return id;
        }
        size_t b = (!s.empty() && (s[0] == '-' || s[0] == '+')) ? 1 : 0;
        if (b == s.size()) fail("'", s, "' is not an integer");
        for (size_t i = b; i < s.size(); ++i)
            if (s[i] < '0' || s[i] > '9') fail("'", s.substr(0, 40), "' is not an integer");
        int64_t v = 0;
        const char* first = s.data() + (s[0] == '+' ? 1 : 0);
        auto r = std::from_chars(first, s.data() + s.size(), v);
        if (r.ec == std::errc() && r.ptr == s.data() + s.size()) return make_int(v);
        return make_str(PyKind::BigInt, s.size() > 40 ? s.substr(0, 40) + "..." : s);
    }

    // ---- strings
    std::string quoted_string(const std::string& l) {  // STRING: a Python 2 repr
        if (l.size() < 2 || (l[0] != '\'' && l[0] != '"') || l.back() != l[0])
            fail("argument is not a quoted string");
        std::string out;
        for (size_t i = 1; i + 1 < l.size(); ++i) {
            char c = l[i];
            if (c != '\\' || i + 2 >= l.size()) {
                out.push_back(c);
                continue;
            }
            char e = l[++i];
            switch (e) {
                case 'n': out.push_back('\n'); break;
                case 't': out.push_back('\t'); break;
                case 'r': out.push_back('\r'); break;
                case 'a': out.push_back('\a'); break;
                case 'b': out.push_back('\b'); break;
                case 'f': out.push_back('\f'); break;
                case 'v': out.push_back('\v'); break;
                case '\\':
                case '\'':
                case '"': out.push_back(e); break;
                case 'x': {
                    int h1 = i + 1 < l.size() - 1 ? hexval(l[i + 1]) : -1;
                    int h2 = i + 2 < l.size() - 1 ? hexval(l[i + 2]) : -1;
                    if (h1 < 0 || h2 < 0) fail("invalid \\x escape");
                    out.push_back(static_cast<char>(h1 * 16 + h2));
                    i += 2;
                    break;
                }
                default:
                    if (e >= '0' && e <= '7') {
                        int v = e - '0';
                        for (int k = 0;
                             k < 2 && i + 1 < l.size() - 1 && l[i + 1] >= '0' && l[i + 1] <= '7';
                             ++k)
                            v = v * 8 + (l[++i] - '0');
                        out.push_back(static_cast<char>(v & 0xFF));
                    } else {
                        out.push_back('\\');
                        out.push_back(e);
                    }
            }
        }
        return out;
    }
    std::string raw_unicode_escape(const std::string& l) {  // UNICODE
        std::string out;
        for (size_t i = 0; i < l.size(); ++i) {
            const auto c = static_cast<unsigned char>(l[i]);
            if (c == '\\' && i + 1 < l.size() && (l[i + 1] == 'u' || l[i + 1] == 'U')) {
                const size_t digits = l[i + 1] == 'u' ? 4 : 8;
                if (i + 2 + digits > l.size()) fail("truncated \\u escape");
                uint32_t cp = 0;
                for (size_t k = 0; k < digits; ++k) {
                    int h = hexval(l[i + 2 + k]);
                    if (h < 0) fail("invalid \\u escape");
                    cp = cp * 16 + static_cast<uint32_t>(h);
                }
                if (cp > 0x10FFFF) fail("code point beyond U+10FFFF");
                append_utf8(out, cp);
                i += 1 + digits;
            } else {
                append_utf8(out, c);  // other bytes are latin-1 code points
            }
        }
        return out;
    }
    uint64_t length(int bytes, bool is_signed) {
        uint64_t v = le(bytes);
        if (is_signed && bytes == 4 && (v & 0x80000000u)) fail("negative length");
        if (bytes == 8 && (v >> 63)) fail("negative length");
        if (v > n_ - pos_)
            fail("argument of ", v, " bytes runs past the end of the stream (", n_ - pos_,
                 " left; truncated)");
        return v;
    }
    uint32_t counted(PyKind k, int bytes, bool is_signed) {
        const uint64_t len = length(bytes, is_signed);
        const uint8_t* p = take(len);
        return make_str(k, std::string(reinterpret_cast<const char*>(p), len));
    }

    // ---- globals and calls
    uint32_t global(std::string module, std::string name) {
        if (module.empty() || name.empty()) fail("empty module or name");
        uint32_t id = make(PyKind::Global);
        if (!pickle_global_allowed(module, name)) ++doc_.foreign_[module + "." + name];
        obj(id).s = std::move(module);
        obj(id).name = std::move(name);
        return id;
    }
    // callee(*args, **kwargs): allow-listed callees are interpreted, everything else is inert.
    uint32_t call(uint32_t callee, uint32_t args, uint32_t kwargs) {
        const PyKind ck = obj(callee).kind;  // copies: make() below may move the arena
        const bool g = ck == PyKind::Global;
        const std::string mod = g ? obj(callee).s : std::string();
        const std::string nm = g ? obj(callee).name : std::string();
        if (obj(args).kind != PyKind::Tuple)
            fail("call arguments are ", doc_.describe(args), ", not a tuple");
        const std::vector<uint32_t> a = obj(args).items;
        if (g && mod == "collections" && nm == "OrderedDict" && kwargs == kNoObject) {
            uint32_t d = make(PyKind::Dict);
            obj(d).ordered = true;
            if (a.size() == 1) {  // OrderedDict(iterable of pairs)
                const PyObject& src = obj(a[0]);
                if (src.kind == PyKind::Dict) {
                    obj(d).items = src.items;
                } else if (src.kind == PyKind::List || src.kind == PyKind::Tuple) {
                    for (uint32_t p : src.items) {
                        const PyObject& pr = obj(p);
                        if ((pr.kind != PyKind::Tuple && pr.kind != PyKind::List) ||
                            pr.items.size() != 2)
                            fail("OrderedDict item is not a pair");
                        obj(d).items.push_back(pr.items[0]);
                        obj(d).items.push_back(pr.items[1]);
                    }
                } else {
                    fail("OrderedDict argument is ", doc_.describe(a[0]));
                }
            } else if (!a.empty()) {
                fail("OrderedDict takes at most 1 argument, got ", a.size());
            }
            return d;
        }
        if (g && mod == "_codecs" && nm == "encode" && kwargs == kNoObject && a.size() == 2 &&
            obj(a[0]).kind == PyKind::Str && obj(a[1]).kind == PyKind::Str &&
            (obj(a[1]).s == "latin1" || obj(a[1]).s == "latin-1")) {
            std::string bytes;
            if (!utf8_to_latin1(obj(a[0]).s, bytes)) fail("_codecs.encode: not latin-1 text");
            return make_str(PyKind::Bytes, std::move(bytes));
        }
        const bool builtin =
            g && (mod == "builtins" || mod == "__builtin__") && kwargs == kNoObject;
        if (builtin && nm == "bytes" && a.empty()) return make_str(PyKind::Bytes, "");
        if (builtin && (nm == "set" || nm == "frozenset") && a.size() <= 1) {
            std::vector<uint32_t> items;
            if (a.size() == 1) {
                const PyObject& src = obj(a[0]);
                if (src.kind != PyKind::List && src.kind != PyKind::Tuple)
                    fail(nm, "() of ", doc_.describe(a[0]));
                items = src.items;
            }
            return make_seq(nm == "set" ? PyKind::Set : PyKind::FrozenSet, std::move(items));
        }
        const bool tensor = g && is_tensor_rebuild(mod, nm) && kwargs == kNoObject;
        uint32_t o = make(tensor ? PyKind::Tensor : PyKind::Object);
        obj(o).callee = callee;
        obj(o).args = args;
        obj(o).kwargs = kwargs;
        obj(o).name = g ? mod + "." + nm : std::string("<") + py_kind_name(ck) + ">";
        return o;
    }

    // ---- one opcode; false after STOP
    bool step() {
        switch (op_) {
            case 0x80: {  // PROTO
                const uint8_t v = *take(1);
                if (v > 5) fail("protocol ", int(v), " is newer than 5");
                doc_.protocol_ = std::max<int>(doc_.protocol_, v);
                return true;
            }
            case 0x95: {  // FRAME: a length hint only
                const uint64_t len = le(8);
                if (len > n_ - pos_) fail("frame of ", len, " bytes runs past the end (truncated)");
                return true;
            }
            case '.': {  // STOP
                doc_.root_ = pop();
                return false;
            }
            case '(':
                if (marks_.size() >= lim_.max_marks)
                    fail("more than ", lim_.max_marks, " nested MARKs (limit)");
                marks_.push_back(stack_.size());
                return true;
            case '0':
                if (stack_.size() > fence()) stack_.pop_back();
                else if (!marks_.empty()) pop_mark();
                else fail("stack underflow");
                return true;
            case '1': pop_mark(); return true;
            case '2': {
                uint32_t t = top();
                push(t);
                return true;
            }
            case 'N': push(make(PyKind::None)); return true;
            case 0x88:
            case 0x89: {
                uint32_t id = make(PyKind::Bool);
                obj(id).i = op_ == 0x88;
                push(id);
                return true;
            }
            case 'I': push(int_from_text(line(), true)); return true;
            case 'L': push(int_from_text(line(), false)); return true;
            case 'J': push(make_int(static_cast<int32_t>(le(4)))); return true;
            case 'K': push(make_int(static_cast<int64_t>(le(1)))); return true;
            case 'M': push(make_int(static_cast<int64_t>(le(2)))); return true;
            case 0x8a: {
                const uint64_t k = length(1, false);
                push(int_from_le_bytes(take(k), k));
                return true;
            }
            case 0x8b: {
                const uint64_t k = length(4, true);
                push(int_from_le_bytes(take(k), k));
                return true;
            }
            case 'F': {
                std::string s = line();
                double v = 0;
                auto r = std::from_chars(s.data(), s.data() + s.size(), v);
                if (r.ec != std::errc() || r.ptr != s.data() + s.size())
                    fail("'", s.substr(0, 40), "' is not a float");
                uint32_t id = make(PyKind::Float);
                obj(id).f = v;
                push(id);
                return true;
            }
            case 'G': {
                const uint8_t* p = take(8);
                uint64_t bits = 0;
                for (int b = 0; b < 8; ++b) bits = (bits << 8) | p[b];  // big-endian
                double v;
                std::memcpy(&v, &bits, 8);
                uint32_t id = make(PyKind::Float);
                obj(id).f = v;
                push(id);
                return true;
            }
            case 'S': push(make_str(PyKind::Str, quoted_string(line()))); return true;
            case 'T': push(counted(PyKind::Str, 4, true)); return true;
            case 'U': push(counted(PyKind::Str, 1, false)); return true;
            case 'V': push(make_str(PyKind::Str, raw_unicode_escape(line()))); return true;
            case 'X': push(counted(PyKind::Str, 4, false)); return true;
            case 0x8c: push(counted(PyKind::Str, 1, false)); return true;
            case 0x8d: push(counted(PyKind::Str, 8, false)); return true;
            case 'B': push(counted(PyKind::Bytes, 4, false)); return true;
            case 'C': push(counted(PyKind::Bytes, 1, false)); return true;
            case 0x8e: push(counted(PyKind::Bytes, 8, false)); return true;
            case 0x96: push(counted(PyKind::Bytes, 8, false)); return true;  // BYTEARRAY8
            case 0x97: fail("out-of-band buffers (protocol 5 NEXT_BUFFER) are not supported");
            case 0x98: top(); return true;  // READONLY_BUFFER: no effect on a value
            case ')': push(make(PyKind::Tuple)); return true;
            case 't': push(make_seq(PyKind::Tuple, pop_mark())); return true;
            case 0x85:
            case 0x86:
            case 0x87: {
                const size_t k = op_ - 0x84;
                std::vector<uint32_t> items(k);
                for (size_t j = k; j-- > 0;) items[j] = pop();
                push(make_seq(PyKind::Tuple, std::move(items)));
                return true;
            }
            case ']': push(make(PyKind::List)); return true;
            case 'l': push(make_seq(PyKind::List, pop_mark())); return true;
            case '}': push(make(PyKind::Dict)); return true;
            case 'd': {
                std::vector<uint32_t> items = pop_mark();
                if (items.size() % 2) fail("odd number of items (", items.size(), ") for a dict");
                push(make_seq(PyKind::Dict, std::move(items)));
                return true;
            }
            case 0x8f: push(make(PyKind::Set)); return true;
            case 0x91: push(make_seq(PyKind::FrozenSet, pop_mark())); return true;
            case 'a': {
                uint32_t v = pop();
                append(top(), {v});
                return true;
            }
            case 'e': {
                std::vector<uint32_t> v = pop_mark();
                append(top(), v);
                return true;
            }
            case 's': {
                uint32_t v = pop(), k = pop();
                setitems(top(), {k, v});
                return true;
            }
            case 'u': {
                std::vector<uint32_t> kv = pop_mark();
                if (kv.size() % 2) fail("odd number of items (", kv.size(), ") for SETITEMS");
                setitems(top(), kv);
                return true;
            }
            case 0x90: {  // ADDITEMS
                std::vector<uint32_t> v = pop_mark();
                PyObject& s = obj(top());
                if (s.kind != PyKind::Set) fail("ADDITEMS on ", doc_.describe(top()));
                s.items.insert(s.items.end(), v.begin(), v.end());
                return true;
            }
            case 'g': memo_get(memo_key_line()); return true;
            case 'h': memo_get(le(1)); return true;
            case 'j': memo_get(le(4)); return true;
            case 'p': memo_put(memo_key_line()); return true;
            case 'q': memo_put(le(1)); return true;
            case 'r': memo_put(le(4)); return true;
            case 0x94: memo_put(memo_.size()); return true;  // MEMOIZE
            case 'c': {
                std::string m = line();
                std::string nm = line();
                push(global(std::move(m), std::move(nm)));
                return true;
            }
            case 0x93: {  // STACK_GLOBAL
                uint32_t nm = pop(), m = pop();
                if (obj(nm).kind != PyKind::Str || obj(m).kind != PyKind::Str)
                    fail("module and name must be strings, got ", doc_.describe(m), " and ",
                         doc_.describe(nm));
                push(global(obj(m).s, obj(nm).s));
                return true;
            }
            case 'R': {
                uint32_t args = pop(), callee = pop();
                push(call(callee, args, kNoObject));
                return true;
            }
            case 0x81: {  // NEWOBJ: cls.__new__(cls, *args)
                uint32_t args = pop(), cls = pop();
                push(call(cls, args, kNoObject));
                return true;
            }
            case 0x92: {  // NEWOBJ_EX
                uint32_t kwargs = pop(), args = pop(), cls = pop();
                if (obj(kwargs).kind != PyKind::Dict) fail("keyword arguments are not a dict");
                push(call(cls, args, kwargs));
                return true;
            }
            case 'i': {  // INST module\nname\n, args since the mark
                std::string m = line();
                std::string nm = line();
                std::vector<uint32_t> a = pop_mark();
                uint32_t g = global(std::move(m), std::move(nm));
                push(call(g, make_seq(PyKind::Tuple, std::move(a)), kNoObject));
                return true;
            }
            case 'o': {  // OBJ: class and args since the mark
                std::vector<uint32_t> a = pop_mark();
                if (a.empty()) fail("OBJ without a class");
                uint32_t cls = a.front();
                a.erase(a.begin());
                push(call(cls, make_seq(PyKind::Tuple, std::move(a)), kNoObject));
                return true;
            }
            case 'b': {  // BUILD: obj.__setstate__(state), recorded
                uint32_t state = pop();
                PyObject& o = obj(top());
                if (o.kind != PyKind::Object && o.kind != PyKind::Dict && o.kind != PyKind::Tensor)
                    fail("BUILD on ", doc_.describe(top()));
                o.state = state;
                return true;
            }
            case 'P': {
                uint32_t pid = make_str(PyKind::Str, line());
                push(make_seq(PyKind::PersistentId, {pid}));
                return true;
            }
            case 'Q': {
                uint32_t pid = pop();
                push(make_seq(PyKind::PersistentId, {pid}));
                return true;
            }
            case 0x82:
                fail("extension registry code ", le(1), " (copyreg extensions are not supported)");
            case 0x83:
                fail("extension registry code ", le(2), " (copyreg extensions are not supported)");
            case 0x84:
                fail("extension registry code ", le(4), " (copyreg extensions are not supported)");
            default: fail("unknown opcode (not pickle data, or corrupt)");
        }
    }

    void append(uint32_t target, const std::vector<uint32_t>& v) {
        PyObject& o = obj(target);
        if (o.kind == PyKind::List || o.kind == PyKind::Object)
            o.items.insert(o.items.end(), v.begin(), v.end());
        else fail("APPEND to ", doc_.describe(target));
    }
    void setitems(uint32_t target, const std::vector<uint32_t>& kv) {
        PyObject& o = obj(target);
        if (o.kind == PyKind::Dict) o.items.insert(o.items.end(), kv.begin(), kv.end());
        else if (o.kind == PyKind::Object) o.kv.insert(o.kv.end(), kv.begin(), kv.end());
        else fail("SETITEM on ", doc_.describe(target));
    }

    const uint8_t* d_;
    size_t n_;
    PickleLimits lim_;
    size_t pos_ = 0, op_at_ = 0;
    uint8_t op_ = 0;
    PickleDoc doc_;
    std::vector<uint32_t> stack_;
    std::vector<size_t> marks_;
    std::unordered_map<uint64_t, uint32_t> memo_;
};

PickleDoc unpickle(const uint8_t* data, size_t n, const std::string& source,
                   const PickleLimits& limits) {
    RPF_CHECK(data != nullptr || n == 0, source, ": pickle: no data");
    return Unpickler(data, n, source, limits).run();
}

}  // namespace rpf::io
