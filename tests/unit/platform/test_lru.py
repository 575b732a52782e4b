"""The one LRU cache (kg_schema/lru.py) that kg_api's query vectors and the planner's retrievals use."""

from kg_schema.lru import LruCache


def test_the_least_recently_used_is_evicted() -> None:
    cache: LruCache[str, list[int]] = LruCache(2)
    cache.put("a", [1])
    cache.put("b", [2])
    assert cache.get("a") == [1]  # a is now the most recent
    cache.put("c", [3])
    assert cache.get("b") is None and "b" not in cache
    assert cache.get("a") == [1] and cache.get("c") == [3]
    assert len(cache) == 2


def test_an_empty_value_is_a_hit() -> None:
    cache: LruCache[str, list[int]] = LruCache(1)
    cache.put("none found", [])
    assert cache.get("none found") == []


def test_size_zero_keeps_nothing() -> None:
    off: LruCache[str, int] = LruCache(0)
    off.put("a", 1)
    assert off.get("a") is None and len(off) == 0
