// DataLoader: seeded order and per-sample seeds, worker threads with bounded prefetch, collation.
#include "datasets/loader.hpp"

#include <algorithm>
#include <numeric>
#include <set>

namespace rpf::data {

DataLoader::DataLoader(std::vector<std::shared_ptr<Dataset>> datasets, LoaderOptions opt)
    : ds_(std::move(datasets)), opt_(std::move(opt)) {
    if (opt_.batch_size < 1) throw Error("batch_size must be >= 1");
    if (opt_.num_workers < 0) throw Error("num_workers must be >= 0");
    for (size_t d = 0; d < ds_.size(); ++d) {
        const size_t n = opt_.limit_per_dataset ? std::min(ds_[d]->size(), opt_.limit_per_dataset)
                                                : ds_[d]->size();
        for (size_t i = 0; i < n; ++i) items_.emplace_back(int(d), i);
    }
    if (opt_.limit && items_.size() > opt_.limit) items_.resize(opt_.limit);
    if (items_.empty()) {
        std::string which;
        for (const auto& d : ds_)
            which += (which.empty() ? "" : ", ") + d->name() + " " + d->split();
        throw Error("DataLoader: the selected datasets (" + (which.empty() ? "none" : which) +
                    ") hold no objects");
    }
    order_.resize(items_.size());
    std::iota(order_.begin(), order_.end(), size_t(0));
}

DataLoader::~DataLoader() { stop_workers(); }

size_t DataLoader::num_batches() const {
    const size_t n = order_.size(), bs = size_t(opt_.batch_size);
    return opt_.drop_last ? n / bs : (n + bs - 1) / bs;
}

Sample DataLoader::make(size_t global, uint64_t epoch) const {
    const size_t n = items_.size();
    for (size_t attempt = 0; attempt < n; ++attempt) {
        const auto [d, local] = items_[(global + attempt) % n];
        const Dataset& ds = *ds_[size_t(d)];
        try {
            ObjectData obj = ds.load(local);
            Sample s = make_sample(obj, opt_.pipeline, ds.up_axis(),
                                   derive_seed(opt_.seed, epoch, global));
            s.index = int(local);
            return s;
        } catch (const DataError& e) {
            if (ds.on_bad() == OnBad::Fail) throw;
            static std::mutex m;
            static std::set<std::string> reported;
            std::lock_guard<std::mutex> lock(m);
            if (reported.insert(e.what()).second) warn(std::string(e.what()) + " (skipped)");
        }
    }
    throw DataError("", "", "every object of the selected datasets is bad");
}

Batch DataLoader::build_batch(size_t b, uint64_t epoch) const {
    const size_t bs = size_t(opt_.batch_size);
    const size_t lo = b * bs, hi = std::min(order_.size(), lo + bs);
    std::vector<Sample> samples;
    samples.reserve(hi - lo);
    for (size_t i = lo; i < hi; ++i) samples.push_back(make(order_[i], epoch));
    return collate(std::move(samples), opt_.keep_samples);
}

void DataLoader::stop_workers() {
    {
        std::lock_guard<std::mutex> lock(mu_);
        stopping_ = true;
    }
    cv_work_.notify_all();
    for (auto& t : workers_) t.join();
    workers_.clear();
    stopping_ = false;
    done_.clear();
    errors_.clear();
}

void DataLoader::start_epoch(uint64_t epoch) {
    stop_workers();
    epoch_ = epoch;
    started_ = true;
    next_out_ = 0;
    next_job_ = 0;
    std::iota(order_.begin(), order_.end(), size_t(0));
    if (opt_.shuffle) {
        Rng rng(derive_seed(opt_.seed, epoch, 0x5e1ec7ULL));
        rng.shuffle(order_);
    }
    for (int w = 0; w < opt_.num_workers; ++w) workers_.emplace_back([this] { worker_main(); });
}

void DataLoader::worker_main() {
    const size_t window = size_t(std::max(1, opt_.num_workers * std::max(1, opt_.prefetch)));
    const size_t total = num_batches();
    for (;;) {
        size_t job;
        {
            std::unique_lock<std::mutex> lock(mu_);
            cv_work_.wait(lock, [&] {
                return stopping_ || (next_job_ < total && next_job_ < next_out_ + window);
            });
            if (stopping_) return;
            job = next_job_++;
        }
        Batch batch;
        std::exception_ptr err;
        try {
            batch = build_batch(job, epoch_);
        } catch (...) {
            err = std::current_exception();
        }
        {
            std::lock_guard<std::mutex> lock(mu_);
            if (err) errors_[job] = std::move(err);  // the worker keeps no reference
            else done_[job] = std::move(batch);
        }
        cv_done_.notify_all();
    }
}

bool DataLoader::next(Batch& out) {
    if (!started_) start_epoch(0);
    if (next_out_ >= num_batches()) return false;
    if (opt_.num_workers == 0) {
        out = build_batch(next_out_++, epoch_);
        return true;
    }
    std::unique_lock<std::mutex> lock(mu_);
    cv_done_.wait(lock, [&] { return done_.count(next_out_) || errors_.count(next_out_); });
    if (errors_.count(next_out_)) {
        auto e = std::move(errors_[next_out_]);
        errors_.erase(next_out_);
        ++next_out_;
        lock.unlock();
        cv_work_.notify_all();
        std::rethrow_exception(e);
    }
    out = std::move(done_[next_out_]);
    done_.erase(next_out_);
    ++next_out_;
    lock.unlock();
    cv_work_.notify_all();
    return true;
}

}  // namespace rpf::data
