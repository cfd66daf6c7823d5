// `rpf convert IN.ckpt --out OUT.safetensors [--encoder-config FILE.json] [--anchor-fixed]`: an
// official RPF checkpoint (Lightning .ckpt, torch.save) as an rpf-cl model file (full model) or
// encoder file (pretraining checkpoint), streamed: storages go straight from the input to the
// output, nothing from the file is run (model/io/convert.hpp), and nothing is written on error.
#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>

#include "host/cli/cli_support.hpp"
#include "host/cli/command.hpp"
#include "host/error.hpp"
#include "model/io/convert.hpp"

using namespace rpf;
using namespace rpf::cli;

namespace {

int cmd_convert(int argc, char** argv) {
    CLI::App app{"Convert an official RPF checkpoint (.ckpt) to an rpf-cl model or encoder file"};
    std::string in, out, encoder_config;
    bool anchor_fixed = false, no_crc = false;
    app.add_option("input", in,
                   "RPF_base_full_anchorfree_ep2000.ckpt, RPF_base_full_ep2000.ckpt "
                   "(with --anchor-fixed) or RPF_base_pretrain_ep600.ckpt")
        ->required();
    app.add_option("--out", out, "output safetensors file (written atomically)")->required();
    app.add_option("--encoder-config", encoder_config,
                   "JSON of PTv3 constructor arguments (enc_num_head, enc_patch_size, "
                   "dec_num_head, dec_patch_size, grid_size, order, ...) for an encoder other "
                   "than the released one (default: the official ptv3_object.yaml)");
    app.add_flag(
        "--anchor-fixed", anchor_fixed,
        "the anchor-fixed objective (v1.0: RPF_base_full_ep2000.ckpt); default anchor-free");
    app.add_flag("--no-crc", no_crc, "skip the CRC-32 check of the storages");
    if (int rc = parse_or_exit(app, argc, argv)) return rc < 0 ? 0 : rc;
    RPF_CHECK(in != out, out, ": the output would overwrite the input");
    const auto t0 = std::chrono::steady_clock::now();
    ConvertOptions o = convert_options(encoder_config, anchor_fixed);
    o.verify_crc = !no_crc;
    io::ByteSource src = io::ByteSource::open_file(in);
    RPF_CHECK(io::sniff_torch_format(src) != io::TorchFormat::kUnknown, in,
              ": not a PyTorch checkpoint (a safetensors file loads without conversion)");
    io::TorchFile f(std::move(src));
    f.set_verify_crc(o.verify_crc);
    CheckpointPlan p = plan_conversion(f, o);
    RPF_CHECK(p.kind == CheckpointKind::kFullModel || !anchor_fixed, in,
              ": --anchor-fixed applies to a full model, this is a pretrained encoder");
    convert_to_file(f, p, out);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("rpf convert: %s: %s\n  wrote %s: %zu tensors in %.2f s\n", in.c_str(),
                plan_summary(p).c_str(), out.c_str(), p.outputs.size(), s);
    return 0;
}

}  // namespace

RPF_COMMAND("convert", "official RPF checkpoint (.ckpt) -> rpf-cl model or encoder file",
            cmd_convert);
