// The object classes where events and concepts end ((:Event|Concept)-[:ENDS_NEAR {count, share}]->(:ObjectClass)),
// one node per name across datasets.
CREATE CONSTRAINT object_class_name IF NOT EXISTS FOR (o:ObjectClass) REQUIRE o.name IS UNIQUE;
