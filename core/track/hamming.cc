#include "core/track/hamming.h"

#include "core/base/thread_pool.h"

#include <cstring>

#include <opencv2/core.hpp>

namespace resectar::track {

namespace {

inline void Load(const std::uint8_t* p, std::uint64_t v[4]) { std::memcpy(v, p, 32); }

int HammingTable(const std::uint8_t* a, const std::uint8_t* b) {
  static const struct Table {
    std::uint8_t bits[256];
    Table() {
      for (int i = 0; i < 256; ++i) bits[i] = static_cast<std::uint8_t>(__builtin_popcount(static_cast<unsigned>(i)));
    }
  } table;
  int d = 0;
  for (int i = 0; i < 32; ++i) d += table.bits[a[i] ^ b[i]];
  return d;
}

__attribute__((target("popcnt"))) int HammingPopcnt(const std::uint8_t* a, const std::uint8_t* b) {
  std::uint64_t x[4], y[4];
  Load(a, x);
  Load(b, y);
  return __builtin_popcountll(x[0] ^ y[0]) + __builtin_popcountll(x[1] ^ y[1]) + __builtin_popcountll(x[2] ^ y[2]) +
         __builtin_popcountll(x[3] ^ y[3]);
}

// Exact for the place-aware second as well: `second` stays the minimum over the rows of other
// places than the best's. A new best from another place demotes the old best (no smaller row
// of another place can have been seen); a row of the best's own place only replaces the best.
inline void Keep(Knn2& k, int d, int j, const int* place) {
  if (place && k.best >= 0 && place[j] == place[k.best]) {
    if (d < k.best_distance) {
      k.best_distance = d;
      k.best = j;
    }
    return;
  }
  if (d < k.best_distance) {
    k.second_distance = k.best_distance;
    k.best_distance = d;
    k.best = j;
  } else if (d < k.second_distance) {
    k.second_distance = d;
  }
}

// Four queries against each database row: every row is loaded once per four queries.
__attribute__((target("popcnt"))) void Knn2Popcnt(const std::uint8_t* q, int begin, int end, const std::uint8_t* db,
                                                   int ndb, Knn2* out, const int* place) {
  int i = begin;
  for (; i + 4 <= end; i += 4) {
    std::uint64_t a[4][4];
    for (int k = 0; k < 4; ++k) Load(q + 32 * static_cast<std::size_t>(i + k), a[k]);
    Knn2 r[4];
    for (int j = 0; j < ndb; ++j) {
      std::uint64_t y[4];
      Load(db + 32 * static_cast<std::size_t>(j), y);
      for (int k = 0; k < 4; ++k) {
        const int d = __builtin_popcountll(a[k][0] ^ y[0]) + __builtin_popcountll(a[k][1] ^ y[1]) +
                      __builtin_popcountll(a[k][2] ^ y[2]) + __builtin_popcountll(a[k][3] ^ y[3]);
        Keep(r[k], d, j, place);
      }
    }
    for (int k = 0; k < 4; ++k) out[i + k] = r[k];
  }
  for (; i < end; ++i) {
    Knn2 r;
    for (int j = 0; j < ndb; ++j) Keep(r, HammingPopcnt(q + 32 * static_cast<std::size_t>(i), db + 32 * static_cast<std::size_t>(j)), j, place);
    out[i] = r;
  }
}

void Knn2Table(const std::uint8_t* q, int begin, int end, const std::uint8_t* db, int ndb, Knn2* out, const int* place) {
  for (int i = begin; i < end; ++i) {
    Knn2 r;
    for (int j = 0; j < ndb; ++j) Keep(r, HammingTable(q + 32 * static_cast<std::size_t>(i), db + 32 * static_cast<std::size_t>(j)), j, place);
    out[i] = r;
  }
}

bool HavePopcnt() {
  static const bool have = __builtin_cpu_supports("popcnt");
  return have;
}

}  // namespace

int Hamming256(const std::uint8_t* a, const std::uint8_t* b) {
  return HavePopcnt() ? HammingPopcnt(a, b) : HammingTable(a, b);
}

void HammingKnn2(const std::uint8_t* queries, int nq, const std::uint8_t* database, int ndb, Knn2* out, const int* place) {
  if (nq <= 0) return;
  const bool popcnt = HavePopcnt();
  // Blocks of 64 queries, shared among the pool's threads.
  const int blocks = (nq + 63) / 64;
  base::SharedThreadPool().ParallelFor(0, blocks, [&](std::ptrdiff_t block) {
    {
      const int b = static_cast<int>(block);
      const int begin = 64 * b, end = std::min(nq, begin + 64);
      if (popcnt) {
        Knn2Popcnt(queries, begin, end, database, ndb, out, place);
      } else {
        Knn2Table(queries, begin, end, database, ndb, out, place);
      }
    }
  });
}

}  // namespace resectar::track
