// Stopping on a signal (model/train/run_support.hpp): StopOnSignal sees SIGINT/SIGTERM and restores
// the previous handlers; `rpf train` interrupted by SIGINT mid-run finishes its step, leaves a
// checkpoint of that step and throws "interrupted", and the same command then resumes from it.
#include <doctest/doctest.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include "datasets/generators.hpp"
#include "datasets/tools.hpp"
#include "host/safetensors.hpp"
#include "model/train/run_support.hpp"
#include "model/train/trainer.hpp"
#include "tests/model_support.hpp"
#include "tests/ref_support.hpp"

using namespace rpf;

namespace {
int g_seen = 0;
void count_signal(int) { ++g_seen; }
}  // namespace

TEST_CASE("StopOnSignal: SIGINT and SIGTERM set the flag; the old handlers come back") {
    auto prev = std::signal(SIGINT, count_signal);
    std::signal(SIGTERM, count_signal);
    {
        StopOnSignal stop;
        CHECK(!stop.requested());
        std::raise(SIGTERM);
        CHECK(stop.requested());
    }
    {
        StopOnSignal stop;  // a new loop starts unstopped
        CHECK(!stop.requested());
        std::raise(SIGINT);
        CHECK(stop.requested());
    }
    g_seen = 0;
    std::raise(SIGINT);  // the test's own handler again
    std::raise(SIGTERM);
    CHECK(g_seen == 2);
    std::signal(SIGINT, prev);
    std::signal(SIGTERM, SIG_DFL);
}

TEST_CASE("rpf train stopped by SIGINT keeps the finished steps and resumes from them") {
    test::TempDir tmp("rpf-sigint");
    const std::string root = tmp.path;
    test::write_cylinder_set(root + "/data", 4, 1, 2);
    Device& dev = test::device();
    TrainOptions o = test::tiny_train_options(root + "/data");
    o.out_dir = root + "/run";
    o.ckpt_every = 1000;  // only the interruption writes a checkpoint
    o.log_every = 1;
    o.steps = 100000;  // would take hours: only the signal ends it
    std::thread killer([&] {
        for (int i = 0; i < 600; ++i) {  // wait for the first logged step (at most 60 s)
            std::ifstream f(root + "/run/log.jsonl");
            std::string line;
            if (std::getline(f, line) && !line.empty()) break;
            std::this_thread::sleep_for(std::chrono::milliseconds(100));
        }
        std::raise(SIGINT);
    });
    CHECK_THROWS_WITH_AS(train_flow(dev, o), doctest::Contains("interrupted at step"), Error);
    killer.join();
    SafeTensors st = read_safetensors(root + "/run/last.safetensors");
    const int64_t done =
        nlohmann::json::parse(st.metadata.at("train_state")).at("step").get<int64_t>();
    CHECK(done >= 1);
    CHECK(done < 1000);
    o.steps = done + 2;  // the same run, resumed
    TrainSummary s = train_flow(dev, o);
    CHECK(s.steps_done == done + 2);
}
