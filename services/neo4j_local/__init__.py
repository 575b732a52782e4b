"""Neo4j 5.26 Community assembled from Maven Central and run without Docker."""
