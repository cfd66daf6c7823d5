// BatchNorm recalibration (model/train/bn_recalibration.hpp) on a tiny PTv3: recomputed on one
// batch, the running statistics are that batch's statistics, so the eval-mode features of the batch
// match its train-mode features (up to the unbiased/biased variance factor n/(n-1)); with the
// initial statistics they are far apart. Flags and num_batches_tracked are restored; an encoder
// without BatchNorm is left alone.
#include <doctest/doctest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>

#include "datasets/generators.hpp"
#include "datasets/tools.hpp"
#include "model/encoder/ptv3/encoder.hpp"
#include "model/flow/rectified_flow.hpp"
#include "model/io/bundle.hpp"
#include "model/train/bn_recalibration.hpp"
#include "tests/model_support.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;

namespace {
double rel_diff(const std::vector<float>& a, const std::vector<float>& b) {
    double num = 0, den = 0;
    for (size_t i = 0; i < a.size(); ++i) {
        num += (double(a[i]) - b[i]) * (double(a[i]) - b[i]);
        den += double(b[i]) * b[i];
    }
    return std::sqrt(num / std::max(den, 1e-30));
}
}  // namespace

TEST_CASE("BatchNorm recalibration: running statistics become the batch statistics") {
    test::TempDir tmp("rpf-bn-recal");
    const std::string root = tmp.path;
    test::write_cylinder_set(root + "/data", 4, 0, 3);
    data::DatasetOptions dopt;
    dopt.split = "train";
    data::LoaderOptions lo;
    lo.batch_size = 2;
    lo.pipeline.num_points = 128;
    lo.pipeline.train = true;
    data::DataLoader loader(data::open_data_root(root + "/data", {}, dopt), lo);
    data::Batch x;
    REQUIRE(loader.next(x));

    Device& dev = test::device();
    ag::ParamStore params;
    const Ptv3Config cfg = ptv3_config_from_json(
        R"({"in_channels":6,"enc_depths":[1,1],"enc_channels":[16,32],"enc_num_head":[1,2],)"
        R"("enc_patch_size":[64,64],"dec_depths":[1],"dec_channels":[16],"dec_num_head":[1],)"
        R"("dec_patch_size":[64],"mlp_ratio":2,"grid_size":0.05,)"
        R"("order":["z","z-trans","hilbert","hilbert-trans"],"drop_path":0.3})");
    Ptv3Encoder enc(dev, params, cfg, "", 11);
    DeviceBatch db = upload_batch(dev, x);
    auto features = [&](bool training) {
        enc.set_training(training);
        enc.set_deterministic(true);
        ag::Tape tape;
        tape.enabled = false;
        return enc.encode(tape, db.enc)->value.to_host();
    };
    const std::vector<float> train_f = features(true);  // batch statistics
    enc.set_training(true);  // that forward updated the running statistics: start over
    {
        auto buf = enc.buffers();
        SafeTensors st;
        for (auto& [name, t] : buf) {
            if (t.dtype == "F32") {
                const bool var = name.find("running_var") != std::string::npos;
                t = st_from_f32(t.shape, std::vector<float>(size_t(t.numel()), var ? 1.f : 0.f));
            }
            st.tensors[name] = t;
        }
        enc.load_buffers(st);
    }
    const double before = rel_diff(features(false), train_f);

    enc.set_training(false);
    enc.set_deterministic(false);
    const auto counts_before = enc.buffers();
    int calls = 0;
    BnRecalibration r = recalibrate_batch_norm(
        dev, enc, [&](data::Batch& b) { return calls++ == 0 ? (b = x, true) : false; }, 5);
    CHECK(r.batches == 1);  // `next` ran dry after one batch
    CHECK(r.points == 2 * 128);
    CHECK(!enc.training());  // flags restored
    CHECK(!enc.deterministic());
    for (const auto& [name, t] : enc.buffers())
        if (t.dtype == "I64") CHECK(t.data == counts_before.at(name).data);
    const double after = rel_diff(features(false), train_f);
    MESSAGE("eval vs train features: before " << before << ", after " << after);
    CHECK(after < 0.02);
    CHECK(before > 10 * after);

    // An MLP encoder has no BatchNorm: nothing is done, `next` is not even called.
    ag::ParamStore p2;
    auto mlp = make_encoder(dev, p2, R"({"kind":"mlp","out_dim":16,"hidden":16})", 1);
    calls = 0;
    CHECK(recalibrate_batch_norm(
              dev, *mlp, [&](data::Batch&) { return ++calls > 0; }, 3)
              .batches == 0);
    CHECK(calls == 0);
}
