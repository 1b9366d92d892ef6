// The exact Hamming 2-nearest-neighbour search against a plain reference, including the ties
// and the odd query counts (blocks of four, the remainder) that the fast path handles apart.
#include "core/track/hamming.h"

#include <algorithm>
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

// With places, the second-nearest is the nearest row of another place than the best's, exactly:
// checked against a brute force over random places (groups of up to five near-copies, as one
// surface point seen from several keyframes), so the ratio test no longer rejects a match for
// resembling its own other views.
TEST(Hamming, Knn2WithPlacesTakesTheSecondFromAnotherPlace) {
  std::mt19937 rng(23);
  const int ndb = 403;
  std::vector<std::uint8_t> db(32 * ndb);
  std::vector<int> place(ndb);
  for (int j = 0; j < ndb;) {
    const int copies = 1 + static_cast<int>(rng() % 5);
    std::uint8_t base[32];
    for (auto& b : base) b = static_cast<std::uint8_t>(rng());
    for (int c = 0; c < copies && j < ndb; ++c, ++j) {
      for (int k = 0; k < 32; ++k) db[32 * j + k] = static_cast<std::uint8_t>(base[k] ^ (rng() % 3 == 0 ? 1 << (rng() % 8) : 0));
      place[j] = j - c;  // the place's first row
    }
  }
  const int nq = 133;
  std::vector<std::uint8_t> q(32 * nq);
  for (int i = 0; i < nq; ++i) {
    const int src = static_cast<int>(rng() % ndb);
    for (int k = 0; k < 32; ++k) q[32 * i + k] = static_cast<std::uint8_t>(db[32 * src + k] ^ (rng() % 4 == 0 ? 1 << (rng() % 8) : 0));
  }
  std::vector<Knn2> with(nq), without(nq);
  HammingKnn2(q.data(), nq, db.data(), ndb, with.data(), place.data());
  HammingKnn2(q.data(), nq, db.data(), ndb, without.data());
  int wider = 0;
  for (int i = 0; i < nq; ++i) {
    int best = 1000, best_j = -1;
    for (int j = 0; j < ndb; ++j) {
      const int d = Reference(&q[32 * i], &db[32 * j]);
      if (d < best) best = d, best_j = j;
    }
    int second = 257;
    for (int j = 0; j < ndb; ++j) {
      if (place[j] != place[best_j]) second = std::min(second, Reference(&q[32 * i], &db[32 * j]));
    }
    EXPECT_EQ(with[i].best_distance, best) << "query " << i;
    EXPECT_EQ(with[i].second_distance, second) << "query " << i;
    wider += with[i].second_distance > without[i].second_distance;
  }
  // The near-copies made the plain second-nearest a copy of the best for most queries.
  EXPECT_GT(wider, nq / 2);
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
