// The exact Hamming 2-nearest-neighbour search against a plain reference, including the ties
// and the odd query counts (blocks of four, the remainder) that the fast path handles apart.
#include "core/track/hamming.h"

#include <bitset>
#include <cstring>
#include <random>
#include <vector>

#include <gtest/gtest.h>

namespace resectar::track {
namespace {

int Reference(const std::uint8_t* a, const std::uint8_t* b) {
  int d = 0;
  for (int i = 0; i < 32; ++i) d += static_cast<int>(std::bitset<8>(a[i] ^ b[i]).count());
  return d;
}

TEST(Hamming, DistanceMatchesBitCounting) {
  std::mt19937 rng(7);
  std::vector<std::uint8_t> a(32), b(32);
  for (int t = 0; t < 200; ++t) {
    for (int i = 0; i < 32; ++i) {
      a[i] = static_cast<std::uint8_t>(rng());
      b[i] = static_cast<std::uint8_t>(rng());
    }
    EXPECT_EQ(Hamming256(a.data(), b.data()), Reference(a.data(), b.data()));
  }
  EXPECT_EQ(Hamming256(a.data(), a.data()), 0);
  std::vector<std::uint8_t> z(32, 0), f(32, 0xff);
  EXPECT_EQ(Hamming256(z.data(), f.data()), 256);
}

TEST(Hamming, Knn2IsExact) {
  std::mt19937 rng(11);
  const int ndb = 517;
  std::vector<std::uint8_t> db(32 * ndb);
  for (auto& v : db) v = static_cast<std::uint8_t>(rng());
  for (const int nq : {1, 3, 4, 7, 64, 65, 130}) {
    std::vector<std::uint8_t> q(32 * nq);
    for (int i = 0; i < nq; ++i) {
      // Half of the queries are noisy copies of a database row (a clear nearest neighbour).
      const int src = static_cast<int>(rng() % ndb);
      for (int k = 0; k < 32; ++k) {
        q[32 * i + k] = (i % 2 == 0) ? static_cast<std::uint8_t>(db[32 * src + k] ^ (rng() % 4 == 0 ? 1 << (rng() % 8) : 0))
                                     : static_cast<std::uint8_t>(rng());
      }
    }
    std::vector<Knn2> out(nq);
    HammingKnn2(q.data(), nq, db.data(), ndb, out.data());
    for (int i = 0; i < nq; ++i) {
      int best = 1000, second = 1000, best_j = -1;
      for (int j = 0; j < ndb; ++j) {
        const int d = Reference(&q[32 * i], &db[32 * j]);
        if (d < best) {
          second = best;
          best = d;
          best_j = j;
        } else if (d < second) {
          second = d;
        }
      }
      EXPECT_EQ(out[i].best_distance, best) << "query " << i << " of " << nq;
      EXPECT_EQ(out[i].second_distance, second) << "query " << i << " of " << nq;
      // Ties may pick either row; the distance must be the best one.
      EXPECT_EQ(Reference(&q[32 * i], &db[32 * out[i].best]), Reference(&q[32 * i], &db[32 * best_j]));
    }
  }
}

TEST(Hamming, Knn2WithOneRowHasNoSecond) {
  std::vector<std::uint8_t> db(32, 0x0f), q(32, 0x00);
  Knn2 out;
  HammingKnn2(q.data(), 1, db.data(), 1, &out);
  EXPECT_EQ(out.best, 0);
  EXPECT_EQ(out.best_distance, 128);
  EXPECT_EQ(out.second_distance, 257);
}

}  // namespace
}  // namespace resectar::track
