// Batches in the official contract (datasets/batch.hpp) and the DataLoader: datasets + batch
// size + seed + worker threads with prefetch -> Batch. Results depend only on (seed, epoch,
// index), never on the number of workers. Bad objects follow the dataset's --on-bad-object.
#pragma once
#include <condition_variable>
#include <exception>
#include <map>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "datasets/batch.hpp"
#include "datasets/dataset.hpp"
#include "datasets/pipeline.hpp"

namespace rpf::data {

struct LoaderOptions {
    int batch_size = 8;
    uint64_t seed = 0;
    int num_workers = 0;   // 0: batches are built in the calling thread
    int prefetch = 2;      // batches in flight per worker
    bool shuffle = false;  // shuffle the order each epoch (seeded by seed, epoch)
    bool drop_last = false;
    bool keep_samples = true;
    size_t limit = 0;  // use only the first `limit` objects of the concatenation (0 = all)
    // Use only the first `limit_per_dataset` objects of EACH dataset (0 = all), applied before
    // `limit`: the official `limit_val_samples`, so that a limited validation set still covers
    // every selected dataset.
    size_t limit_per_dataset = 0;
    PipelineOptions pipeline;
    // The same data settings for evaluation: every object once in file order, built in the
    // calling thread, without the training augmentations.
    LoaderOptions for_validation() const {
        LoaderOptions v = *this;
        v.shuffle = false;
        v.drop_last = false;
        v.num_workers = 0;
        v.pipeline.train = false;
        return v;
    }
};

class DataLoader {
public:
    DataLoader(std::vector<std::shared_ptr<Dataset>> datasets, LoaderOptions opt);
    ~DataLoader();
    DataLoader(const DataLoader&) = delete;
    DataLoader& operator=(const DataLoader&) = delete;

    size_t size() const { return order_.size(); }  // objects per epoch
    size_t num_batches() const;
    // Starts (or restarts) an epoch; the first call is implicit with epoch 0.
    void start_epoch(uint64_t epoch);
    // Next batch of the epoch; false at the end. Rethrows a worker's DataError (on_bad=fail).
    bool next(Batch& out);
    // The sample a given global index gets in an epoch (what the loader would produce).
    Sample make(size_t global_index, uint64_t epoch) const;

private:
    Batch build_batch(size_t b, uint64_t epoch) const;
    void stop_workers();
    void worker_main();

    std::vector<std::shared_ptr<Dataset>> ds_;
    std::vector<std::pair<int, size_t>> items_;  // global index -> (dataset, local index)
    LoaderOptions opt_;
    std::vector<size_t> order_;
    uint64_t epoch_ = 0;
    bool started_ = false;
    size_t next_out_ = 0;

    // worker pool state
    std::vector<std::thread> workers_;
    std::mutex mu_;
    std::condition_variable cv_work_, cv_done_;
    size_t next_job_ = 0;
    bool stopping_ = false;
    std::map<size_t, Batch> done_;
    std::map<size_t, std::exception_ptr> errors_;
};

}  // namespace rpf::data
