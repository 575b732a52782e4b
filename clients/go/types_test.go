package eventkg

// The hand-written types against the committed OpenAPI documents: for every schema a type stands
// for, the same JSON field names, compatible JSON types, pointers (or nil-able slices and maps)
// exactly where the schema allows null, and omitempty on every optional field of a request. A schema
// that is oneOf shapes (a request per mode) is one Go type standing for every shape.

import (
	"encoding/json"
	"os"
	"reflect"
	"sort"
	"strings"
	"testing"
)

type schema struct {
	Type       string             `json:"type"`
	Ref        string             `json:"$ref"`
	AnyOf      []schema           `json:"anyOf"`
	OneOf      []schema           `json:"oneOf"`
	Enum       []string           `json:"enum"`
	Items      *schema            `json:"items"`
	Properties map[string]*schema `json:"properties"`
	Required   []string           `json:"required"`
}

func loadSchemas(t *testing.T, path string) map[string]*schema {
	t.Helper()
	raw, err := os.ReadFile(path)
	if err != nil {
		t.Fatal(err)
	}
	var doc struct {
		Components struct {
			Schemas map[string]*schema `json:"schemas"`
		} `json:"components"`
	}
	if err := json.Unmarshal(raw, &doc); err != nil {
		t.Fatal(err)
	}
	return doc.Components.Schemas
}

var kgTypes = map[string]any{
	"RetrieveRequest": RetrieveRequest{}, "BatchRetrieveRequest": BatchRetrieveRequest{},
	"StartRequest": StartRequest{}, "RetrieveFused": RetrieveRequest{}, "RetrieveSeparate": RetrieveRequest{},
	"StartFused": StartRequest{}, "StartSeparate": StartRequest{}, "EventRef": EventRef{}, "EventDetail": EventDetail{},
	"Transition": Transition{}, "Hit": Hit{}, "RetrieveResponse": RetrieveResponse{},
	"BatchRetrieveResponse": BatchRetrieveResponse{}, "TaskRef": TaskRef{}, "TaskDetail": TaskDetail{},
	"TaskStep": TaskStep{}, "StartHit": StartHit{}, "StartResponse": StartResponse{}, "EventResponse": EventResponse{},
	"TaskResponse": TaskResponse{}, "ConceptRef": ConceptRef{}, "ConceptTransition": ConceptTransition{},
	"ConceptNextResponse": ConceptNextResponse{}, "ConceptEndsResponse": ConceptEndsResponse{},
	"EndsNear": EndsNear{}, "EndObject": EndObject{}, "ModelInfo": ModelInfo{}, "DatasetStats": DatasetStats{},
	"StatsResponse": StatsResponse{}, "LoadRef": LoadRef{}, "ChainStep": ChainStep{}, "TaskChain": TaskChain{}, "TaskPage": TaskPage{}, "TaskPlan": TaskPlan{}, "PlanPage": PlanPage{}, "Readiness": Readiness{}, "Health": Health{},
	"ErrorDetail": ErrorDetail{}, "ErrorResponse": ErrorResponse{},
	"Dataset": Dataset(""), "Mode": Mode(""),
}

var plannerTypes = map[string]any{
	"Subtask": Subtask{}, "PlanRequest": PlanRequest{}, "ReplanRequest": ReplanRequest{},
	"Candidate": Candidate{}, "PlanResponse": PlanResponse{}, "Readiness": Readiness{}, "Health": Health{},
	"Dataset": Dataset(""), "PlanMode": PlanMode(""), "PolicyName": PolicyName(""),
}

var enumValues = map[string][]string{
	"Dataset": {string(Alfred), string(R2R), string(Reverie)}, "Mode": {string(Fused), string(Separate)},
	"PlanMode": {string(PlanD), string(PlanS), string(PlanF)}, "PolicyName": {string(PolicyKG), string(PolicyLLM)},
}

// FastAPI's own validation-error schemas: the clients read them as FieldError.
var unmapped = []string{"HTTPValidationError", "ValidationError"}

// The error envelope, in the planner's document once it declares it (kg_api's does).
var optional = map[string]any{"ErrorResponse": ErrorResponse{}, "ErrorDetail": ErrorDetail{}}

func TestTypesMatchKgAPIOpenAPI(t *testing.T) {
	checkAll(t, loadSchemas(t, "../../docs/openapi.json"), kgTypes)
}

func TestTypesMatchPlannerOpenAPI(t *testing.T) {
	schemas := loadSchemas(t, "../../docs/openapi-planner.json")
	types := map[string]any{}
	for name, v := range plannerTypes {
		types[name] = v
	}
	for name, v := range optional {
		if _, ok := schemas[name]; ok {
			types[name] = v
		}
	}
	checkAll(t, schemas, types)
}

func checkAll(t *testing.T, schemas map[string]*schema, types map[string]any) {
	for name := range schemas {
		if _, ok := types[name]; !ok && !contains2(unmapped, name) {
			t.Errorf("schema %s has no Go type", name)
		}
	}
	for name, v := range types {
		s, ok := schemas[name]
		if !ok {
			t.Errorf("Go type for %s: no such schema", name)
			continue
		}
		if s.Enum != nil {
			got, want := append([]string(nil), enumValues[name]...), append([]string(nil), s.Enum...)
			sort.Strings(got)
			sort.Strings(want)
			if !reflect.DeepEqual(got, want) {
				t.Errorf("%s: constants %v, schema enum %v", name, got, want)
			}
			continue
		}
		typ := reflect.TypeOf(v)
		if s.OneOf != nil {
			checkShapes(t, name, typ, s, types)
			continue
		}
		checkStruct(t, name, typ, s, schemas, strings.HasSuffix(typ.Name(), "Request"))
	}
}

// checkShapes: every shape of a oneOf is the same Go type (each shape's fields are checked as its own schema).
func checkShapes(t *testing.T, name string, typ reflect.Type, s *schema, types map[string]any) {
	for _, shape := range s.OneOf {
		ref := strings.TrimPrefix(shape.Ref, "#/components/schemas/")
		if v, ok := types[ref]; !ok || reflect.TypeOf(v) != typ {
			t.Errorf("%s: its shape %q is not the Go type %s", name, shape.Ref, typ)
		}
	}
}

func contains2(list []string, s string) bool {
	for _, x := range list {
		if x == s {
			return true
		}
	}
	return false
}

func checkStruct(t *testing.T, name string, typ reflect.Type, s *schema, schemas map[string]*schema, request bool) {
	fields := map[string]reflect.StructField{}
	omitempty := map[string]bool{}
	for i := 0; i < typ.NumField(); i++ {
		f := typ.Field(i)
		tag := strings.Split(f.Tag.Get("json"), ",")
		fields[tag[0]] = f
		omitempty[tag[0]] = len(tag) > 1 && tag[1] == "omitempty"
	}
	for prop, ps := range s.Properties {
		f, ok := fields[prop]
		if !ok {
			t.Errorf("%s.%s: in the schema, not in the Go type", name, prop)
			continue
		}
		required := contains2(s.Required, prop)
		nullable, base := nullableBase(ps)
		ft := f.Type
		nilable := ft.Kind() == reflect.Pointer || ft.Kind() == reflect.Slice || ft.Kind() == reflect.Map
		if nullable && !nilable && !(request && omitempty[prop]) { // a request omits its zero value: null
			t.Errorf("%s.%s: nullable in the schema, %s in Go", name, prop, ft)
		}
		if !nullable && ft.Kind() == reflect.Pointer && required {
			t.Errorf("%s.%s: required and not nullable, a pointer in Go", name, prop)
		}
		if request && !required && !omitempty[prop] {
			t.Errorf("%s.%s: optional request field without omitempty (would send a zero value)", name, prop)
		}
		checkType(t, name+"."+prop, ft, base, schemas)
	}
	for prop := range fields {
		if _, ok := s.Properties[prop]; !ok {
			t.Errorf("%s.%s: in the Go type, not in the schema", name, prop)
		}
	}
}

func nullableBase(s *schema) (bool, *schema) {
	if len(s.AnyOf) == 0 {
		return false, s
	}
	var base *schema
	nullable := false
	for i := range s.AnyOf {
		if s.AnyOf[i].Type == "null" {
			nullable = true
		} else {
			base = &s.AnyOf[i]
		}
	}
	return nullable, base
}

func checkType(t *testing.T, where string, ft reflect.Type, s *schema, schemas map[string]*schema) {
	for ft.Kind() == reflect.Pointer {
		ft = ft.Elem()
	}
	if s.Ref != "" {
		ref := schemas[strings.TrimPrefix(s.Ref, "#/components/schemas/")]
		if ref == nil {
			t.Errorf("%s: unknown $ref %s", where, s.Ref)
			return
		}
		if ref.Enum != nil {
			if ft.Kind() != reflect.String {
				t.Errorf("%s: enum %s, %s in Go", where, s.Ref, ft)
			}
			return
		}
		if ft.Kind() != reflect.Struct || !strings.HasSuffix(s.Ref, "/"+ft.Name()) {
			t.Errorf("%s: %s in the schema, %s in Go", where, s.Ref, ft)
		}
		return
	}
	want := map[string][]reflect.Kind{
		"string": {reflect.String}, "integer": {reflect.Int, reflect.Int64}, "number": {reflect.Float64},
		"boolean": {reflect.Bool}, "array": {reflect.Slice}, "object": {reflect.Map, reflect.Struct},
	}[s.Type]
	if want == nil {
		return // a free-form value: anything decodes into it
	}
	ok := false
	for _, k := range want {
		ok = ok || ft.Kind() == k
	}
	if !ok {
		t.Errorf("%s: %s in the schema, %s in Go", where, s.Type, ft)
		return
	}
	if s.Type == "array" && s.Items != nil {
		checkType(t, where+"[]", ft.Elem(), s.Items, schemas)
	}
}
