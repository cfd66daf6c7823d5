// `rpf pretrain`: overlap-aware encoder pretraining as the official RPF_base_pretrain config
// runs it (BCE on per-point overlap labels, AdamW lr 1e-4 weight decay 1e-5,
// CosineAnnealingWarmRestarts, gradient clip 1.0, validation accuracy/precision/recall/F1), on
// the shared resumable loop (model/train/loop.hpp: atomic checkpoints with weights, optimizer
// moments and train state, a JSON-lines log), writing DIR/encoder.safetensors for `rpf train
// --encoder-ckpt`; and the overlap evaluation of `rpf overlap --data`. The overlap model is
// model/encoder/overlap_model.hpp, its files model/io/encoder_checkpoint.hpp, the prediction on
// part files model/infer/overlap_files.hpp.
#pragma once
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "datasets/loader.hpp"
#include "model/encoder/overlap_model.hpp"
#include "model/infer/overlap_files.hpp"
#include "model/io/encoder_checkpoint.hpp"
#include "model/train/schedule.hpp"

namespace rpf {

struct OverlapEval {
    OverlapCounts counts;
    OverlapMetrics metrics;  // over every point of the evaluated objects (micro average)
    std::map<std::string, OverlapCounts> per_dataset;  // the same counts, dataset by dataset
    double loss = 0;                                   // BCE, mean over every point
    int objects = 0;
    double seconds = 0;
};
// Eval mode over the loader's first `limit` objects (0: all); needs compute_overlap labels.
// A limited validation set should be cut per dataset (LoaderOptions::limit_per_dataset).
OverlapEval evaluate_overlap(OverlapModel& m, data::DataLoader& loader, size_t limit,
                             bool progress);
// "official" | "normalized" (--overlap-tau); throws naming the bad value.
data::OverlapTau parse_overlap_tau(const std::string& s);
// {"loss","accuracy","precision","recall","f1","positive_rate","predicted_rate","objects",
//  "points","counts":{tp,fp,tn,fn},"per_dataset":{name:{f1,precision,recall,accuracy,
//  positive_rate,points}}}: what `rpf pretrain` and `rpf overlap --data` print.
nlohmann::json overlap_eval_json(const OverlapEval& r);

struct PretrainOptions {
    std::string data_root;
    std::vector<std::string> datasets;  // empty: all under data_root
    std::string out_dir;
    EncoderSpec encoder;
    int64_t steps = 1000;
    int batch_size = 8;
    int num_points = 0;          // 0: the preset's (official 5000, small 1000, tiny 400)
    float lr = 1e-4f;            // official
    float weight_decay = 1e-5f;  // official
    int64_t restart_period = 0;  // T_0 in steps; 0: steps / 6 (official T_0 100 of 600 epochs)
    double clip = 1.0;           // official gradient_clip_val
    uint64_t seed = 0;
    int workers = 1;
    int64_t val_every = 0;  // 0: only at the end
    int val_limit = 100;    // validation objects PER DATASET (0: the whole split)
    int64_t ckpt_every = 100;
    int64_t log_every = 10;
    bool resume = true;           // continue from DIR/last.safetensors when it exists
    bool require_resume = false;  // --resume: fail when there is nothing to resume
    // normalized (default): tau in the frame the labels are computed in; official: the
    // official unit mix-up, right only for data in about unit-size file units
    // (datasets/README.md, "Overlap labels and the tau unit mismatch").
    std::string overlap_tau = "normalized";
    std::string on_bad = "fail";
    // Training batches over which the BatchNorm running statistics are recomputed before each
    // validation and at the end (model/train/bn_recalibration.hpp); 0: off (the official
    // behaviour).
    int bn_recalibrate = 32;
    bool progress = true;
};

struct PretrainSummary {
    int64_t steps_done = 0;
    double final_loss = 0;  // EMA of the training loss
    OverlapEval last_val;   // the last validation (objects == 0 when none ran)
    double best_val_f1 = -1;
    double seconds = 0;
    std::string encoder_path;  // DIR/encoder.safetensors
};

PretrainSummary pretrain_encoder(Device& dev, const PretrainOptions& opt);

}  // namespace rpf
