// Cosine vector indexes on event and task embeddings: one fused over all datasets, one per dataset
// label (separate retrieval). {{embedding_dimension}} is the configured model's dimension.
CREATE VECTOR INDEX event_embedding IF NOT EXISTS FOR (n:Event) ON n.embedding OPTIONS {indexConfig: {`vector.dimensions`: {{embedding_dimension}}, `vector.similarity_function`: 'cosine'}};
CREATE VECTOR INDEX alfred_event_embedding IF NOT EXISTS FOR (n:AlfredEvent) ON n.embedding OPTIONS {indexConfig: {`vector.dimensions`: {{embedding_dimension}}, `vector.similarity_function`: 'cosine'}};
CREATE VECTOR INDEX r2r_event_embedding IF NOT EXISTS FOR (n:R2REvent) ON n.embedding OPTIONS {indexConfig: {`vector.dimensions`: {{embedding_dimension}}, `vector.similarity_function`: 'cosine'}};
CREATE VECTOR INDEX reverie_event_embedding IF NOT EXISTS FOR (n:ReverieEvent) ON n.embedding OPTIONS {indexConfig: {`vector.dimensions`: {{embedding_dimension}}, `vector.similarity_function`: 'cosine'}};
CREATE VECTOR INDEX task_embedding IF NOT EXISTS FOR (n:Task) ON n.embedding OPTIONS {indexConfig: {`vector.dimensions`: {{embedding_dimension}}, `vector.similarity_function`: 'cosine'}};
CREATE VECTOR INDEX alfred_task_embedding IF NOT EXISTS FOR (n:AlfredTask) ON n.embedding OPTIONS {indexConfig: {`vector.dimensions`: {{embedding_dimension}}, `vector.similarity_function`: 'cosine'}};
CREATE VECTOR INDEX r2r_task_embedding IF NOT EXISTS FOR (n:R2RTask) ON n.embedding OPTIONS {indexConfig: {`vector.dimensions`: {{embedding_dimension}}, `vector.similarity_function`: 'cosine'}};
CREATE VECTOR INDEX reverie_task_embedding IF NOT EXISTS FOR (n:ReverieTask) ON n.embedding OPTIONS {indexConfig: {`vector.dimensions`: {{embedding_dimension}}, `vector.similarity_function`: 'cosine'}};
