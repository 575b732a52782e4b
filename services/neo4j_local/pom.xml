<?xml version="1.0" encoding="UTF-8"?>
<!-- Resolves the jars of a Neo4j Community server home; `eventkg neo4j install` copies them to lib/. -->
<project xmlns="http://maven.apache.org/POM/4.0.0">
  <modelVersion>4.0.0</modelVersion>
  <groupId>vln-eventkg</groupId>
  <artifactId>neo4j-server-home</artifactId>
  <version>1</version>
  <packaging>pom</packaging>
  <dependencies>
    <dependency><groupId>org.neo4j</groupId><artifactId>neo4j</artifactId><version>@NEO4J_VERSION@</version></dependency>
    <dependency><groupId>org.neo4j.app</groupId><artifactId>neo4j-server</artifactId><version>@NEO4J_VERSION@</version></dependency>
    <dependency><groupId>org.neo4j.client</groupId><artifactId>neo4j-browser</artifactId><version>@BROWSER_VERSION@</version></dependency>
  </dependencies>
</project>
